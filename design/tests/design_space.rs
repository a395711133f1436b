//! The paper's design reproduces the shipped geometry; parameters, shards and logs parse back
//! exactly (property tests); bad designs and configurations are refused with their reason.

use std::str::FromStr;

use lantern_design::evaluation_log::{Evaluation, header, read_csv, row};
use lantern_design::{
    DesignConfig, DesignSpace, FiguresOfMerit, FreeParameter, LanternDesign, Parameter, Ring, RingShape, Shard,
    latin_hypercube, merge_shards,
};
use lantern_model::lantern_geometry::LanternGeometry;
use proptest::prelude::*;

#[test]
fn the_default_design_is_the_shipped_paper_geometry() {
    let shipped = LanternGeometry::load(std::path::Path::new(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../examples/paper-19port.toml"
    )))
    .unwrap();
    let made = LanternDesign::default().geometry().unwrap();
    assert_eq!(made.cores.len(), 19);
    for (a, b) in made.cores.iter().zip(&shipped.cores) {
        assert!(
            (a.x_um - b.x_um).abs() < 1e-9 && (a.y_um - b.y_um).abs() < 1e-9,
            "{a:?} vs {b:?}"
        );
        assert!((a.radius_um - b.radius_um).abs() < 1e-12);
    }
    for (a, b) in [
        (made.jacket_index, shipped.jacket_index),
        (made.core_index, shipped.core_index),
        (made.cladding_radius_um, shipped.cladding_radius_um),
        (made.length_um, shipped.length_um),
        (made.taper_factor, shipped.taper_factor),
    ] {
        assert!((a - b).abs() < 1e-12, "{a} vs {b}");
    }
    // The paper's entrance V number (design.md).
    assert!((LanternDesign::default().entrance_v_number() - 9.37).abs() < 0.01);
}

#[test]
fn presets_have_their_port_counts_and_valid_geometries() {
    for ports in [3, 6, 19] {
        let d = LanternDesign::preset(ports).unwrap();
        assert_eq!(d.ports(), ports);
        assert_eq!(d.geometry().unwrap().ports(), ports);
    }
    assert!(LanternDesign::preset(7).is_err());
}

#[test]
fn impossible_designs_are_refused_with_their_reason() {
    let mut d = LanternDesign::default();
    d.rings[2].radius_um = 18.4; // cores reach outside the 18.5 um cladding
    assert!(d.geometry().unwrap_err().to_string().contains("outside the cladding"));
    d = LanternDesign::default();
    d.rings[1].radius_um = 0.3; // the first ring collides with the centre core
    assert!(d.geometry().unwrap_err().to_string().contains("overlap"));
    d = LanternDesign::default();
    d.rings[2] = Ring {
        count: 7,
        radius_um: 14.8,
        shape: RingShape::Hexagon,
        angle_deg: 0.0,
    };
    assert!(d.geometry().unwrap_err().to_string().contains("multiple of 6"));
    d = LanternDesign::default();
    d.sensed_nolls = vec![1, 2];
    assert!(d.check_modes().is_err());
}

#[test]
fn a_design_space_maps_the_unit_box_onto_its_bounds() {
    let free = vec![
        FreeParameter {
            parameter: Parameter::FNumber,
            min: 5.0,
            max: 8.0,
        },
        FreeParameter {
            parameter: Parameter::RingAngleDeg(2),
            min: 0.0,
            max: 30.0,
        },
    ];
    let space = DesignSpace::new(LanternDesign::default(), free.clone(), "test").unwrap();
    assert_eq!(space.values(&[0.5, 1.0]), vec![6.5, 30.0]);
    assert_eq!(space.values(&[-1.0, 2.0]), vec![5.0, 30.0]); // clamped into the box
    let u0 = space.base_coordinates();
    assert!((u0[0] - 0.5).abs() < 1e-12 && u0[1] == 0.0);
    assert_eq!(space.design(&u0), LanternDesign::default());
    let mut twice = free.clone();
    twice.push(free[0]);
    assert!(DesignSpace::new(LanternDesign::default(), twice, "test").is_err());
    let no_ring = vec![FreeParameter {
        parameter: Parameter::RingRadiusUm(3),
        min: 1.0,
        max: 2.0,
    }];
    assert!(DesignSpace::new(LanternDesign::default(), no_ring, "test").is_err());
    let excludes_base = vec![FreeParameter {
        parameter: Parameter::FNumber,
        min: 7.0,
        max: 8.0,
    }];
    assert!(DesignSpace::new(LanternDesign::default(), excludes_base, "test").is_err());
}

#[test]
fn the_shipped_study_parses_and_bad_configs_name_their_line() {
    for name in ["design-19port.toml", "design-19port-refine.toml"] {
        let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("../examples")
            .join(name);
        let config = DesignConfig::load(&path).unwrap();
        assert_eq!(config.design.ports(), 19);
        assert!(!config.free.is_empty());
    }
    let err = DesignConfig::from_toml("pupil_pixels = 60\n[search]\nmethod = \"simplex\"\n", "bad.toml").unwrap_err();
    assert!(err.to_string().contains("bad.toml: line 3"), "{err}");
    let err =
        DesignConfig::from_toml("[[free]]\nparameter = \"radius\"\nmin = 1.0\nmax = 2.0\n", "bad.toml").unwrap_err();
    assert!(err.to_string().contains("unknown parameter"), "{err}");
    let err = DesignConfig::from_toml("[sweep]\nsamples = 0\n", "bad.toml").unwrap_err();
    assert!(
        err.to_string().contains("bad.toml: [sweep] samples must be at least 1"),
        "{err}"
    );
    let err = DesignConfig::from_toml("[merit]\nrange_samples = 0\n", "bad.toml").unwrap_err();
    assert!(
        err.to_string().contains("range_samples = 0") && err.to_string().contains("range = 0.5"),
        "{err}"
    );
    assert!(DesignConfig::from_toml("[merit]\nrange_samples = 0\n[objective]\nrange = 0.0\n", "ok.toml").is_ok());
}

#[test]
fn latin_hypercube_puts_one_point_in_every_stratum() {
    let points = latin_hypercube(16, 3, 5);
    for axis in 0..3 {
        let mut strata: Vec<usize> = points.iter().map(|p| (p[axis] * 16.0) as usize).collect();
        strata.sort_unstable();
        assert_eq!(strata, (0..16).collect::<Vec<_>>());
    }
    assert_eq!(points, latin_hypercube(16, 3, 5));
    assert_ne!(points, latin_hypercube(16, 3, 6));
}

fn evaluation(index: usize, u: Vec<f64>, figures: Option<FiguresOfMerit>) -> Evaluation {
    Evaluation {
        index,
        values: u.iter().map(|v| 10.0 * v).collect(),
        u,
        figures,
        objective: if figures.is_some() { -1.25 } else { 1e3 },
        seconds: 0.5,
        status: if figures.is_some() {
            "ok".into()
        } else {
            "cores 0 and 1 overlap".into()
        },
    }
}

#[test]
fn shards_join_into_the_whole_sweep_and_a_missing_one_is_named() {
    let dir = std::env::temp_dir().join(format!("lantern-design-shards-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let names = vec!["f_number".to_string()];
    let total = 7;
    for index in 0..3 {
        let shard = Shard { index, count: 3 };
        let mut text = header(&names) + "\n";
        for i in shard.indices(total) {
            text += &(row(&evaluation(i, vec![i as f64 / 7.0], None)) + "\n");
        }
        std::fs::write(shard.file(&dir), text).unwrap();
    }
    let rows = merge_shards(&dir, 3, total, &names).unwrap();
    assert_eq!(
        rows.iter().map(|e| e.index).collect::<Vec<_>>(),
        (0..total).collect::<Vec<_>>()
    );
    std::fs::remove_file(Shard { index: 1, count: 3 }.file(&dir)).unwrap();
    let err = merge_shards(&dir, 3, total, &names).unwrap_err();
    assert!(err.to_string().contains("shard 1/3 is missing"), "{err}");
    std::fs::remove_dir_all(&dir).unwrap();
}

proptest! {
    #[test]
    fn shards_partition_any_batch(total in 0usize..200, count in 1usize..17) {
        let mut all: Vec<usize> = (0..count).flat_map(|index| Shard { index, count }.indices(total)).collect();
        all.sort_unstable();
        prop_assert_eq!(all, (0..total).collect::<Vec<_>>());
        let text = format!("{}/{count}", count - 1);
        prop_assert_eq!(Shard::from_str(&text).unwrap(), Shard { index: count - 1, count });
        let past_end = format!("{count}/{count}");
        prop_assert!(Shard::from_str(&past_end).is_err());
    }

    #[test]
    fn parameter_names_parse_back(k in 0usize..50, which in 0usize..10) {
        let p = [
            Parameter::CladdingRadiusUm, Parameter::CoreRadiusUm, Parameter::RingRadiusUm(k),
            Parameter::RingAngleDeg(k), Parameter::IndexContrast, Parameter::JacketNa,
            Parameter::TaperFactor, Parameter::LengthUm, Parameter::FNumber, Parameter::RingRadiusUm(0),
        ][which];
        prop_assert_eq!(Parameter::from_str(&p.to_string()).unwrap(), p);
    }

    #[test]
    fn log_rows_read_back_exactly(u in proptest::collection::vec(0.0f64..=1.0, 1..5), crb in 1e-6f64..1.0, ok in any::<bool>()) {
        let names: Vec<String> = (0..u.len()).map(|i| format!("ring_radius_um[{i}]")).collect();
        let figures = ok.then_some(FiguresOfMerit { crb_rad: crb, condition_number: 3.5, range_rms_rad: f64::NAN, throughput: 0.9 });
        let e = evaluation(4, u, figures);
        let path = std::env::temp_dir().join(format!("lantern-design-log-{}-{}.csv", std::process::id(), crb.to_bits()));
        std::fs::write(&path, header(&names) + "\n" + &row(&e) + "\n").unwrap();
        let back = read_csv(&path, &names).unwrap();
        std::fs::remove_file(&path).unwrap();
        prop_assert_eq!(back.len(), 1);
        let b = &back[0];
        prop_assert_eq!(&b.u, &e.u);
        prop_assert_eq!(&b.values, &e.values);
        prop_assert_eq!(b.objective, e.objective);
        prop_assert_eq!(&b.status, &e.status);
        prop_assert_eq!(b.figures.map(|f| f.crb_rad), e.figures.map(|f| f.crb_rad));
    }
}
