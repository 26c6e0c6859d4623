//! Config loading: both profiles are valid; bad files name the file, the key and the problem.

use calm::config::{Config, ConfigError};

#[test]
fn builtin_profiles_load_and_validate() {
    for p in ["quick", "paper"] {
        let c = Config::profile(p).unwrap();
        assert_eq!(c.profile, p);
        assert_eq!(c.sim.decimation(), 4);
    }
}

#[test]
fn shipped_files_on_disk_match_the_builtins() {
    for p in ["quick", "paper"] {
        let path = format!("{}/configs/{p}.toml", env!("CARGO_MANIFEST_DIR"));
        Config::load(std::path::Path::new(&path)).unwrap();
    }
}

fn quick_with(from: &str, to: &str) -> String {
    let text = calm::config::PROFILES[0].1;
    assert!(text.contains(from), "fixture: {from}");
    text.replacen(from, to, 1)
}

#[test]
fn unknown_key_is_named() {
    let t = quick_with("\nsubsteps = 2", "\nsubsteps = 2\nsubstepz = 2");
    let e = Config::from_toml(&t, "my.toml").unwrap_err();
    let s = e.to_string();
    assert!(matches!(e, ConfigError::Field { .. }), "{s}");
    assert!(s.contains("my.toml") && s.contains("substepz"), "{s}");
}

#[test]
fn wrong_type_names_the_key_path() {
    let t = quick_with("\nsubsteps = 2", "\nsubsteps = \"four\"");
    let s = Config::from_toml(&t, "my.toml").unwrap_err().to_string();
    assert!(s.contains("sim.substeps"), "{s}");
}

#[test]
fn wrong_count_names_the_key() {
    let t = quick_with(
        "armature = [0.1, 0.1, 0.1, 0.1, 0.1, 0.1]",
        "armature = [0.1, 0.1]",
    );
    let s = Config::from_toml(&t, "my.toml").unwrap_err().to_string();
    assert!(s.contains("sim.armature"), "{s}");
}

#[test]
fn invalid_values_are_rejected_with_key_and_reason() {
    let cases = [
        ("\nsubsteps = 2", "\nsubsteps = 0", "sim.substeps"),
        ("policy_hz = 30.0", "policy_hz = 50.0", "sim.policy_hz"),
        ("box_mass = 0.5", "box_mass = -0.5", "scene.box_mass"),
        (
            "box_mass = [0.3, 1.0]",
            "box_mass = [1.0, 0.3]",
            "randomization.box_mass",
        ),
        (
            "friction_model = \"coulomb\"",
            "friction_model = \"magic\"",
            "sim.friction_model",
        ),
        ("kp = [3500.0,", "kp = [nan,", "sim.kp"),
        (
            "mirror_augmentation = \"joint\"",
            "mirror_augmentation = \"sideways\"",
            "mapper.mirror_augmentation",
        ),
        (
            "pos_init_std = 1.0",
            "pos_init_std = 0.0",
            "mapper.transformer.pos_init_std",
        ),
    ];
    for (from, to, key) in cases {
        let e = Config::from_toml(&quick_with(from, to), "bad.toml").unwrap_err();
        let s = e.to_string();
        assert!(s.contains(key) && s.contains("bad.toml"), "{to}: {s}");
    }
}

#[test]
fn unknown_model_is_rejected() {
    let s = Config::from_toml(
        &quick_with("model = \"ur7e\"", "model = \"ur99\""),
        "x.toml",
    )
    .unwrap_err()
    .to_string();
    assert!(s.contains("robot.model"), "{s}");
}

#[test]
fn not_toml_is_a_parse_error() {
    let e = Config::from_toml("[sim\nx=", "broken.toml").unwrap_err();
    assert!(matches!(e, ConfigError::Parse { .. }));
    assert!(e.to_string().contains("broken.toml"));
}
