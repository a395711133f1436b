//! LP modes against an independent solution (scipy's Bessel functions and root finder,
//! `tests/data/make_lp_reference.py`).

use lantern_model::fibre_modes::{Orientation, StepIndexFibre};

#[test]
fn effective_indices_match_scipy() {
    let path = concat!(env!("CARGO_MANIFEST_DIR"), "/../tests/data/lp_modes_scipy.json");
    let json: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap();
    let cases = json["cases"].as_object().unwrap();
    assert_eq!(cases.len(), 5);
    for (name, case) in cases {
        let fibre = StepIndexFibre {
            core_radius_um: case["core_radius_um"].as_f64().unwrap(),
            core_index: case["n_core"].as_f64().unwrap(),
            cladding_index: case["n_clad"].as_f64().unwrap(),
            wavelength_um: case["wavelength_um"].as_f64().unwrap(),
        };
        assert!(
            (fibre.v_number() - case["V"].as_f64().unwrap()).abs() < 1e-12,
            "{name}: V"
        );
        let ours = fibre.guided_modes().unwrap();
        assert_eq!(
            ours.len() as u64,
            case["mode_count_with_orientations"].as_u64().unwrap(),
            "{name}: mode count"
        );
        let distinct: Vec<_> = ours.iter().filter(|m| m.orientation != Orientation::Sin).collect();
        let theirs = case["modes"].as_array().unwrap();
        assert_eq!(distinct.len(), theirs.len(), "{name}");
        for (mode, want) in distinct.iter().zip(theirs) {
            assert_eq!(
                mode.l as u64,
                want["l"].as_u64().unwrap(),
                "{name}: order of {}",
                mode.label()
            );
            assert_eq!(
                mode.m as u64,
                want["m"].as_u64().unwrap(),
                "{name}: order of {}",
                mode.label()
            );
            let dn = (mode.effective_index - want["neff"].as_f64().unwrap()).abs();
            let du = (mode.u - want["u"].as_f64().unwrap()).abs();
            assert!(
                dn < 1e-13 && du < 1e-9,
                "{name} {}: neff off by {dn:e}, u by {du:e}",
                mode.label()
            );
        }
    }
}
