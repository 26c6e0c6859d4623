//! Effects files (docs/CONTRACT.md §5): the shipped files parse; bad files are clear errors naming the
//! file, the table and the field.

use calm::actuator::{EffectKind, Effects};

#[test]
fn shipped_effects_files_parse_and_single_effect_files_hold_one_kind() {
    let dir = concat!(env!("CARGO_MANIFEST_DIR"), "/configs/effects");
    let mut kinds = Vec::new();
    for entry in std::fs::read_dir(dir).unwrap() {
        let path = entry.unwrap().path();
        let fx = Effects::load(&path).unwrap_or_else(|e| panic!("{e}"));
        let name = path.file_stem().unwrap().to_str().unwrap().to_string();
        if let Some(k) = EffectKind::from_name(&name) {
            assert_eq!(fx.effects.len(), 1, "{name}");
            assert_eq!(fx.effects[0].kind, k);
            kinds.push(k);
        }
    }
    kinds.sort();
    assert_eq!(
        kinds,
        {
            let mut a = EffectKind::ALL.to_vec();
            a.sort();
            a
        },
        "one file per effect kind"
    );
    assert!(
        Effects::load(std::path::Path::new(&format!("{dir}/none.toml")))
            .unwrap()
            .effects
            .is_empty()
    );
    let d = Effects::load(std::path::Path::new(&format!("{dir}/ur7e-default.toml"))).unwrap();
    for k in [
        EffectKind::Coulomb,
        EffectKind::Viscous,
        EffectKind::LoadFriction,
        EffectKind::Backlash,
        EffectKind::Delay,
        EffectKind::CurrentLag,
        EffectKind::TorqueConstant,
        EffectKind::CurrentNoise,
    ] {
        assert!(d.has(k), "default mix lacks {}", k.name());
    }
}

#[test]
fn joints_select_the_values() {
    let fx = Effects::parse(
        "[[effect]]\nkind = \"coulomb\"\njoints = [1, 2]\ntorque = [4.0, 2.5]\n",
        "x.toml",
    )
    .unwrap();
    assert_eq!(
        fx.per_joint(EffectKind::Coulomb, "torque", 0.0),
        [0.0, 4.0, 2.5, 0.0, 0.0, 0.0]
    );
}

#[test]
fn round_trip_through_toml() {
    let text = std::fs::read_to_string(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/configs/effects/ur7e-default.toml"
    ))
    .unwrap();
    let a = Effects::parse(&text, "a").unwrap();
    let b = Effects::parse(&a.to_toml(), "b").unwrap();
    assert_eq!(a.effects, b.effects);
}

#[test]
fn bad_files_name_file_table_and_field() {
    let cases = [
        ("[[effect]]\nkind = \"magic\"\n", "effect[0]", "kind"),
        ("[[effect]]\nkind = \"coulomb\"\n", "effect[0] (coulomb)", "torque"),
        ("[[effect]]\nkind = \"coulomb\"\njoints = [0, 1]\ntorque = [1.0]\n", "effect[0] (coulomb)", "torque"),
        ("[[effect]]\nkind = \"viscous\"\ncoeff = [1, 1, 1, 1, 1, -1]\n", "effect[0] (viscous)", "coeff"),
        ("[[effect]]\nkind = \"delay\"\njoints = [2]\nseconds = 0.01\n[[effect]]\nkind = \"backlash\"\nwidht = [0.1]\njoints = [0]\n", "effect[1] (backlash)", "widht"),
        ("[[effect]]\nkind = \"coulomb\"\njoints = [7]\ntorque = [1.0]\n", "effect[0] (coulomb)", "joints"),
        ("[[effect]]\nkind = \"payload\"\nmass = 1.0\ncom = [0, 0]\n", "effect[0] (payload)", "com"),
        ("[[effect]]\nkind = \"torque_constant\"\nscale = [1, 1, 0, 1, 1, 1]\n", "effect[0] (torque_constant)", "scale"),
        ("[[effect]]\nkind = \"coulomb\"\ntorque = 1.0\njoints = [0]\n[[effect]]\nkind = \"coulomb\"\njoints = [0]\ntorque = 2.0\n", "effect[1] (coulomb)", "joints"),
    ];
    for (text, table, field) in cases {
        let e = Effects::parse(text, "bad.toml").unwrap_err().to_string();
        assert!(
            e.contains("bad.toml") && e.contains(table) && e.contains(&format!("'{field}'")),
            "{text}\n→ {e}"
        );
    }
    assert!(Effects::parse("[[effect\n", "broken.toml")
        .unwrap_err()
        .to_string()
        .contains("broken.toml"));
}
