//! The tolerance box: its cases, the built lanterns they describe, the robust objective as the
//! mean of independently computed objectives, and the gain summary.

use lantern_design::objective::INFEASIBLE;
use lantern_design::tolerance::summarise_gains;
use lantern_design::{
    DesignConfig, DesignStudy, Fidelity, LanternDesign, ToleranceBox, figures_of_merit, tolerance_study,
};

#[test]
fn the_box_is_each_error_alone_at_its_ends_then_joint_draws_inside_it() {
    let tolerances = ToleranceBox::default();
    let cases = tolerances.cases();
    assert_eq!(cases.len(), 1 + 8 + tolerances.joint_draws);
    assert_eq!(cases[0].name, "nominal");
    for (k, case) in cases[1..9].iter().enumerate() {
        let errors = [case.length, case.core_radius, case.outer_ring, case.f_number];
        let sign = if k % 2 == 0 { 1.0 } else { -1.0 };
        for (j, e) in errors.iter().enumerate() {
            assert_eq!(*e, if j == k / 2 { sign } else { 0.0 }, "{}", case.name);
        }
    }
    let joint = &cases[9..];
    for c in joint {
        for e in [c.length, c.core_radius, c.outer_ring, c.f_number] {
            assert!((-1.0..=1.0).contains(&e), "{}: {e}", c.name);
        }
    }
    // Spread over the box, not stuck at a corner or the centre: a uniform draw's mean |e| is 1/2.
    let mean_abs: f64 = joint.iter().map(|c| c.length.abs()).sum::<f64>() / joint.len() as f64;
    assert!((0.25..0.75).contains(&mean_abs), "{mean_abs}");
    assert_eq!(tolerances.cases(), cases, "seeded");
    let other = ToleranceBox { seed: 2, ..tolerances }.cases();
    assert_ne!(other[9..], cases[9..]);
    // The robust search averages over the nominal and the first joint draws, the same ones.
    let robust = ToleranceBox {
        robust_draws: 3,
        ..tolerances
    }
    .robust_cases();
    assert_eq!(robust.len(), 4);
    assert_eq!(robust[1..], cases[9..12]);
}

#[test]
fn a_case_builds_the_lantern_with_exactly_its_errors() {
    let tolerances = ToleranceBox::default();
    let design = LanternDesign::default();
    let cases = tolerances.cases();
    let built = |name: &str| {
        cases
            .iter()
            .find(|c| c.name == name)
            .unwrap()
            .apply(&design, &tolerances)
    };
    assert_eq!(built("nominal"), design);
    assert!((built("length +").length_um - 60_600.0).abs() < 1e-9);
    assert!((built("core radius -").core_radius_um - 0.2695).abs() < 1e-12);
    let outer = built("outer ring +");
    assert!((outer.rings[2].angle_deg - 0.5).abs() < 1e-12);
    assert_eq!(outer.rings[..2], design.rings[..2], "only the outer ring turns");
    assert!((built("f-number -").f_number - 6.37).abs() < 1e-12);
    // The outermost ring turns wherever it is listed.
    let mut reordered = design.clone();
    reordered.rings.reverse();
    let turned = cases[5].apply(&reordered, &tolerances);
    assert_eq!(cases[5].name, "outer ring +");
    assert!((turned.rings[0].angle_deg - 0.5).abs() < 1e-12 && turned.rings[0].radius_um == 14.8);
    assert_eq!(turned.rings[1..], reordered.rings[1..]);
}

/// A quick study on the ideal lantern, the f-number free (the only error the ideal lantern sees).
fn study(robust_draws: usize) -> DesignStudy {
    let config = DesignConfig::from_toml(
        &format!(
            "pupil_pixels = 16\n[[free]]\nparameter = \"f_number\"\nmin = 5.0\nmax = 8.0\n\
             [merit]\nrange_samples = 4\n[tolerance]\nrobust_draws = {robust_draws}\n"
        ),
        "test",
    )
    .unwrap();
    let mut study = DesignStudy::from_config(&config, "test").unwrap();
    study.reference_throughput = 0.9;
    study
}

#[test]
fn the_robust_objective_is_the_mean_of_each_built_lanterns_objective() {
    let fidelity = Fidelity::Ideal { unitary_seed: 1 };
    let u = [0.4];
    let nominal = study(0);
    let e = nominal.evaluate(&u, &fidelity, None, &|| {});
    let figures = e.figures.unwrap();
    assert_eq!(
        e.objective,
        nominal.weights.value(&figures, 0.9),
        "no draws: the nominal objective"
    );
    let robust = study(3);
    let e = robust.evaluate(&u, &fidelity, None, &|| {});
    // Each built lantern by hand: the design at u with its f-number scaled by the draw's error.
    let design = robust.space.design(&u);
    let built_figures: Vec<_> = robust
        .tolerances
        .robust_cases()
        .iter()
        .map(|c| {
            let f_number = design.f_number * (1.0 + 0.02 * c.f_number);
            let built = LanternDesign {
                f_number,
                ..design.clone()
            };
            let model = fidelity
                .model(
                    &built.geometry().unwrap(),
                    built.injection(16).unwrap(),
                    &built.sensed_nolls,
                    None,
                    &|| {},
                )
                .unwrap();
            figures_of_merit(&model, &robust.merit).unwrap()
        })
        .collect();
    let by_hand: Vec<f64> = built_figures.iter().map(|f| robust.weights.value(f, 0.9)).collect();
    assert_eq!(by_hand.len(), 4);
    let mean = by_hand.iter().sum::<f64>() / 4.0;
    assert!((e.objective - mean).abs() < 1e-12, "{} against {mean}", e.objective);
    assert!(
        by_hand.iter().any(|j| (j - by_hand[0]).abs() > 1e-6),
        "the draws move the objective"
    );
    assert_eq!(e.figures, Some(figures), "the nominal figures are logged");
    // Each built lantern against the reference built the same way: its own throughput floor.
    let floors = [0.9, 0.95, 0.85, 0.99];
    let per_case = DesignStudy {
        case_reference_throughputs: floors.to_vec(),
        ..robust.clone()
    };
    let mean: f64 = built_figures
        .iter()
        .zip(floors)
        .map(|(f, floor)| per_case.weights.value(f, floor))
        .sum::<f64>()
        / 4.0;
    let cases: Vec<_> = built_figures.iter().map(|&f| Ok(f)).collect();
    assert!((per_case.objective(&cases) - mean).abs() < 1e-12);
    assert!((mean - e.objective).abs() > 1e-3, "the floors matter here");
    // A built lantern that cannot be made makes the design infeasible, with the reason.
    let cases = vec![Ok(figures), Err(lantern_design::DesignError::config("test", "no"))];
    assert_eq!(robust.objective(&cases), INFEASIBLE);
    assert!(robust.evaluation(&u, &cases, 0.0).status.contains("no"));
}

#[test]
fn a_tolerance_study_scores_every_case_against_the_reference() {
    let fidelity = Fidelity::Ideal { unitary_seed: 1 };
    let s = study(0);
    let design = s.space.design(&[0.8]);
    let reference = s.figures(&s.space.base, &fidelity, None, &|| {}).unwrap();
    let mut seen = 0;
    let report = tolerance_study(&s, &design, reference, &fidelity, None, &|| {}, &mut |_| seen += 1);
    assert_eq!(seen, 25);
    assert_eq!(report.cases.len(), 25);
    let nominal = s.figures(&design, &fidelity, None, &|| {}).unwrap();
    assert!((report.gain.nominal - reference.crb_rad / nominal.crb_rad).abs() < 1e-12);
    // The ideal lantern is blind to the fibre's errors: those cases score as the nominal design.
    for c in report.cases.iter().filter(|c| c.case.f_number == 0.0) {
        assert_eq!(c.gain, Some(report.gain.nominal), "{}", c.case.name);
    }
    let f_plus = &report.cases[7];
    assert_eq!(f_plus.case.name, "f-number +");
    assert!((f_plus.f_number - design.f_number * 1.02).abs() < 1e-12);
    let by_hand = LanternDesign {
        f_number: f_plus.f_number,
        ..design.clone()
    };
    assert!(
        (f_plus.figures.unwrap().crb_rad - s.figures(&by_hand, &fidelity, None, &|| {}).unwrap().crb_rad).abs() < 1e-15
    );
    let gains: Vec<f64> = report.cases.iter().map(|c| c.gain.unwrap()).collect();
    assert_eq!(report.gain.min, gains.iter().copied().fold(f64::INFINITY, f64::min));
    assert_eq!(report.gain.fragile, report.gain.min < 1.5);
    let json = serde_json::to_value(&report).unwrap();
    assert_eq!(json["cases"].as_array().unwrap().len(), 25);
}

#[test]
fn gains_summarise_with_failures_counted_as_fragile() {
    let g = summarise_gains(&[Some(2.0), Some(1.8), Some(2.2), Some(1.6)], 1.5);
    assert_eq!(
        (g.nominal, g.min, g.max, g.median, g.failed, g.fragile),
        (2.0, 1.6, 2.2, 1.9, 0, false)
    );
    let g = summarise_gains(&[Some(2.0), None, Some(1.7)], 1.5);
    assert_eq!((g.median, g.failed, g.fragile), (1.85, 1, true));
    assert!(summarise_gains(&[Some(2.0), Some(1.4)], 1.5).fragile);
    let none = summarise_gains(&[None], 1.5);
    assert!(none.nominal.is_nan() && none.fragile);
}

#[test]
fn bad_boxes_are_refused_by_name() {
    for (table, name) in [
        ("length_fraction = -0.01", "length_fraction"),
        ("outer_ring_deg = nan", "outer_ring_deg"),
        ("f_number_fraction = 0.7", "f_number_fraction"),
        ("joint_draws = 2\nrobust_draws = 3", "robust_draws"),
    ] {
        let err = DesignConfig::from_toml(&format!("[tolerance]\n{table}\n"), "t.toml").unwrap_err();
        assert!(err.to_string().contains(name), "{table}: {err}");
    }
    let err = DesignConfig::from_toml("[tolerance]\nlength = 0.01\n", "t.toml").unwrap_err();
    assert!(err.to_string().contains("length"), "{err}");
}

/// On a beam-propagated lantern (the 3-port preset on a coarse grid) the fibre's errors reach the
/// propagation: each case scores as the design rebuilt by hand with that error, and differs from
/// the nominal design; the nominal case of the reference itself gains exactly 1.
#[test]
fn a_fibre_error_reaches_the_beam_propagation() {
    // f/3 puts the focal spot on the 6 um entrance.
    let design = LanternDesign {
        sensed_nolls: vec![2, 3],
        f_number: 3.0,
        ..LanternDesign::preset(3).unwrap()
    };
    let config = DesignConfig {
        pupil_pixels: 16,
        design: design.clone(),
        merit: lantern_design::MeritSettings {
            range_samples: 0,
            ..Default::default()
        },
        ..DesignConfig::default()
    };
    let study = DesignStudy::from_config(&config, "test").unwrap();
    let fidelity = Fidelity::Bpm {
        dx_um: 2.0,
        dz_um: 500.0,
        width_um: 160.0,
        pml_cells: 8,
        richardson: false,
    };
    let nominal = study.figures(&design, &fidelity, None, &|| {}).unwrap();
    let report = tolerance_study(&study, &design, nominal, &fidelity, None, &|| {}, &mut |_| {});
    assert_eq!(report.gain.nominal, 1.0);
    let by_hand = |edit: &dyn Fn(&mut LanternDesign)| {
        let mut d = design.clone();
        edit(&mut d);
        study.figures(&d, &fidelity, None, &|| {}).unwrap()
    };
    let expected = [
        ("length +", by_hand(&|d| d.length_um *= 1.01)),
        ("core radius -", by_hand(&|d| d.core_radius_um *= 0.98)),
        ("outer ring +", by_hand(&|d| d.rings[0].angle_deg += 0.5)),
        ("f-number -", by_hand(&|d| d.f_number *= 0.98)),
    ];
    for (name, figures) in expected {
        let case = report.cases.iter().find(|c| c.case.name == name).unwrap();
        let f = case.figures.unwrap();
        assert_eq!(
            (f.crb_rad, f.throughput, f.condition_number),
            (figures.crb_rad, figures.throughput, figures.condition_number),
            "{name}"
        );
        let moved = (figures.crb_rad / nominal.crb_rad - 1.0).abs();
        // Turning the only ring turns the whole lantern, which a tip-tilt CRB cannot see but
        // this coarse grid does: only the other errors must move it.
        if name != "outer ring +" {
            assert!(moved > 1e-6, "{name}: the CRB moved by only {moved:e}");
        }
    }
}
