//! Parameter files: the paper's symbols as keys, bad values refused with the key named.

use wiprig_plant_emulator::params::{ParamError, Params, UpperWeight};

const FULL_JSON: &str = r#"{"M": 25, "l_cg": 0.32, "d": 0.7, "I_cg": 2.0, "m": 2.0, "r": 0.15,
  "J": 0.025, "J_m": 5e-4, "b_m": 7e-4, "K_t": 0.07, "K_e": 0.07, "R_m": 0.1, "n": 14,
  "V_max": 24, "g": 9.81}"#;

#[test]
fn full_json_with_the_paper_symbols_loads() {
    assert_eq!(Params::from_json(FULL_JSON).unwrap(), Params::reference());
}

#[test]
fn toml_with_a_base_and_aliases_loads() {
    let p = Params::from_toml("base = \"reference\"\nwheel_radius_m = 0.2\nR_m = 0.2\n").unwrap();
    assert_eq!(p.r, 0.2);
    assert_eq!(p.R_m, 0.2);
    assert_eq!(p.M, Params::reference().M);
}

#[test]
fn missing_key_without_base_is_named() {
    let err = Params::from_json(r#"{"M": 25}"#).unwrap_err();
    assert_eq!(err, ParamError::Missing { key: "l_cg" });
    assert!(err.to_string().contains("l_cg"));
}

#[test]
fn unknown_key_is_rejected_and_named() {
    let err = Params::from_json(r#"{"base": "reference", "M_total": 25}"#).unwrap_err();
    assert!(err.to_string().contains("M_total"), "{err}");
    let err = Params::from_toml("base = \"reference\"\nwheel_radius = 0.2\n").unwrap_err();
    assert!(err.to_string().contains("wheel_radius"), "{err}");
}

#[test]
fn non_physical_values_are_rejected_with_the_key() {
    for (key, value) in [
        ("M", "0"),
        ("l_cg", "-0.1"),
        ("d", "0"),
        ("I_cg", "-2"),
        ("m", "-1"),
        ("r", "0"),
        ("J", "0"),
        ("J_m", "-1e-4"),
        ("b_m", "-1"),
        ("K_t", "0"),
        ("K_e", "-0.07"),
        ("R_m", "0"),
        ("n", "0"),
        ("V_max", "-24"),
        ("g", "0"),
    ] {
        let text = format!(r#"{{"base": "reference", "{key}": {value}}}"#);
        match Params::from_json(&text) {
            Err(ParamError::Invalid { key: k, .. }) => assert_eq!(k, key),
            other => panic!("{key}={value}: {other:?}"),
        }
    }
    // NaN and infinity can only be written in TOML.
    for value in ["nan", "inf", "-inf"] {
        let err = Params::from_toml(&format!("base = \"reference\"\nR_m = {value}\n")).unwrap_err();
        assert!(
            matches!(err, ParamError::Invalid { key: "R_m", .. }),
            "{value}: {err}"
        );
    }
    // Zero friction and rotor inertia are physical (ideal motor).
    Params::from_json(r#"{"base": "reference", "b_m": 0, "J_m": 0}"#).unwrap();
}

#[test]
fn wrong_types_and_unknown_bases_are_parse_errors() {
    assert!(matches!(
        Params::from_json(r#"{"base": "reference", "M": "heavy"}"#),
        Err(ParamError::Parse(_))
    ));
    assert_eq!(
        Params::from_json(r#"{"base": "paper"}"#),
        Err(ParamError::UnknownBase("paper".into()))
    );
    assert!(matches!(
        Params::from_json("not json"),
        Err(ParamError::Parse(_))
    ));
}

#[test]
fn upper_weight_moves_mass_cg_and_inertia_consistently() {
    let p = Params::reference();
    let none = p
        .with_upper_weight(UpperWeight {
            mass_kg: 0.0,
            ..UpperWeight::REFERENCE
        })
        .unwrap();
    let heavy = p
        .with_upper_weight(UpperWeight {
            mass_kg: 10.0,
            ..UpperWeight::REFERENCE
        })
        .unwrap();
    assert!((none.M - 20.0).abs() < 1e-12 && (heavy.M - 30.0).abs() < 1e-12);
    // First moment is additive: M l = M_base l_base + m_w h_w.
    let first_moment = |q: &Params| q.M * q.l_cg;
    assert!((first_moment(&heavy) - first_moment(&none) - 10.0 * 0.8).abs() < 1e-12);
    assert!(none.l_cg < p.l_cg && p.l_cg < heavy.l_cg);
    // Inertia about the axle is additive too: I_cg + M l^2 grows by m_w h_w^2.
    let about_axle = |q: &Params| q.I_cg + q.M * q.l_cg * q.l_cg;
    assert!((about_axle(&heavy) - about_axle(&none) - 10.0 * 0.64).abs() < 1e-12);
    // Through the file format as well.
    let from_file = Params::from_json(r#"{"base": "reference", "upper_weight_kg": 10}"#).unwrap();
    assert_eq!(from_file, heavy);
    let err = Params::from_json(r#"{"base": "reference", "upper_weight_kg": -1}"#).unwrap_err();
    assert!(err.to_string().contains("upper_weight_kg"));
    let err =
        Params::from_json(r#"{"base": "reference", "upper_weight_kg": 2, "M": 30}"#).unwrap_err();
    assert!(err.to_string().contains("upper_weight_kg"));
}
