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

/// The experimental start of issue 17 (`configs/arc-home.toml`, the config of
/// `models/arc-home/`) loads, and differs from the quick profile only in the task's start.
#[test]
fn the_arc_home_config_loads_and_only_changes_the_start() {
    let a = Config::load(std::path::Path::new(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/configs/arc-home.toml"
    )))
    .unwrap();
    let q = Config::profile("quick").unwrap();
    assert_eq!(a.task.region_pan, Some([-0.5, 0.5]));
    assert_eq!(a.task.start_bearing, Some([-0.4, 0.4]));
    assert!(a.task.start_home.is_some() && q.task.start_home.is_none());
    assert_eq!(a.task.max_steps[0], 400);
    assert_eq!(a.teacher, q.teacher);
    assert_eq!(a.task.boxes, q.task.boxes);
}

#[test]
fn profiles_round_trip_through_their_toml_and_the_paper_profile_has_the_papers_settings() {
    // What `calm config` prints is a config file that loads back to the same configuration.
    for p in ["quick", "paper"] {
        let c = Config::profile(p).unwrap();
        let text = toml::to_string(&c).unwrap();
        let back = Config::from_toml(&text, "printed.toml").unwrap();
        assert_eq!(
            serde_json::to_value(&c).unwrap(),
            serde_json::to_value(&back).unwrap(),
            "{p}: the printed configuration does not load back to itself"
        );
    }
    // The paper's rates and mapper (docs/CONTRACT.md §1, §4).
    let paper = Config::profile("paper").unwrap();
    assert_eq!((paper.sim.physics_hz, paper.sim.policy_hz), (120.0, 30.0));
    let m = &paper.mapper;
    assert_eq!((m.history, m.horizon), (120, 60));
    let t = &m.transformer;
    assert_eq!((t.d_model, t.layers, t.heads), (128, 4, 8));
    // Files written with the former key names (`pd_substeps`, `substeps`) still load.
    let old = calm::config::PROFILES[0]
        .1
        .replacen("pd_updates = ", "pd_substeps = ", 1)
        .replacen("solver_iterations = ", "substeps = ", 1);
    let c = Config::from_toml(&old, "old.toml").unwrap();
    assert_eq!((c.sim.pd_updates, c.sim.solver_iterations), (1, 2));
    // Files from before the PGS keys get rapier's one pass, and the twin's four.
    let no_pgs: Vec<&str> = calm::config::PROFILES[0]
        .1
        .lines()
        .filter(|l| !l.contains("pgs_iterations"))
        .collect();
    let c = Config::from_toml(&no_pgs.join("\n"), "older.toml").unwrap();
    assert_eq!((c.sim.pgs_iterations, c.sim.twin_pgs_iterations), (1, 4));
}

/// The paper profile carries issue 17's task, the same as `configs/table-home.toml` (whose
/// teachers are in `models/table-home/`): the arm from home, both boxes anywhere in the 33 cm deep
/// placement region, turned ±45°. The quick profile keeps the squeeze-pose start it says it
/// shrinks the task to (the shipped teachers and student were trained on it).
#[test]
fn the_paper_profile_has_issue_17s_task_and_quick_shrinks_it() {
    let paper = Config::profile("paper").unwrap();
    let table_home = Config::load(std::path::Path::new(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/configs/table-home.toml"
    )))
    .unwrap();
    assert_eq!(paper.task, table_home.task);
    assert_eq!(paper.router.max_steps, table_home.router.max_steps);
    assert_eq!(
        (paper.teacher.bc_rounds, paper.teacher.bc_steps),
        (table_home.teacher.bc_rounds, table_home.teacher.bc_steps)
    );
    let t = &paper.task;
    assert!(t.start_home.is_some());
    assert_eq!(t.start_dyaw, [-0.785, 0.785]);
    assert!(t.start_dx[1] - t.start_dx[0] >= 0.30);
    assert_eq!(t.boxes.len(), 2);
    let quick = Config::profile("quick").unwrap();
    assert!(quick.task.start_home.is_none() && quick.task.start_dx[0] > 0.0);
    assert_eq!(quick.task.boxes, t.boxes);
}

fn quick_with(from: &str, to: &str) -> String {
    let text = calm::config::PROFILES[0].1;
    assert!(text.contains(from), "fixture: {from}");
    text.replacen(from, to, 1)
}

#[test]
fn unknown_key_is_named() {
    let t = quick_with(
        "\nsolver_iterations = 2",
        "\nsolver_iterations = 2\nsubstepz = 2",
    );
    let e = Config::from_toml(&t, "my.toml").unwrap_err();
    let s = e.to_string();
    assert!(matches!(e, ConfigError::Field { .. }), "{s}");
    assert!(s.contains("my.toml") && s.contains("substepz"), "{s}");
}

#[test]
fn wrong_type_names_the_key_path() {
    let t = quick_with("\nsolver_iterations = 2", "\nsolver_iterations = \"four\"");
    let s = Config::from_toml(&t, "my.toml").unwrap_err().to_string();
    assert!(s.contains("sim.solver_iterations"), "{s}");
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
        (
            "\nsolver_iterations = 2",
            "\nsolver_iterations = 0",
            "sim.solver_iterations",
        ),
        (
            "\ntwin_pgs_iterations = 4",
            "\ntwin_pgs_iterations = 0",
            "sim.twin_pgs_iterations",
        ),
        (
            "\npgs_iterations = 1",
            "\npgs_iterations = 65",
            "sim.pgs_iterations",
        ),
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
        // 120 rows do not split into tokens of 7; dense supervision needs one row per token
        // (the quick profile's Transformer has tokens of 4).
        ("patch = 4", "patch = 7", "mapper.transformer.patch"),
        (
            "dense_positions = 1",
            "dense_positions = 8",
            "mapper.transformer.dense_positions",
        ),
        (
            "hysteresis_widths = [0.0005,",
            "hysteresis_widths = [-0.0005,",
            "mapper.hysteresis_widths",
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

/// The epoch cap keeps an epoch near `epoch_windows` on more data and leaves small data alone.
#[test]
fn the_mapper_epoch_cap_grows_the_stride_with_the_data() {
    let cfg = calm::config::Config::profile("quick").unwrap().mapper;
    assert_eq!(cfg.train_stride_for(57_421), 4);
    assert_eq!(cfg.train_stride_for(1_000), 4);
    let big = 575_000;
    let k = cfg.train_stride_for(big);
    assert!(big / k <= 14_400 && big / (k - 1) > 14_400, "stride {k}");
    assert_eq!(cfg.eval_stride_for(14_221), 4);
    let paper = calm::config::Config::profile("paper").unwrap().mapper;
    assert_eq!(paper.train_stride_for(big), paper.train_stride);
}

#[test]
fn both_paper_boxes_with_their_own_grasp_regions_and_bad_box_lists_are_errors() {
    let c = Config::profile("quick").unwrap();
    let fams = c.task.box_families();
    let names: Vec<&str> = fams.iter().map(|f| f.name.as_str()).collect();
    assert_eq!(names, ["large", "small"]);
    // The large box's region is the task origin; the small one keeps the large box's near face
    // and base-side edge, so it sits (0.31 − 0.155)/2 nearer the base.
    let large = c.task.region_centre(&[0.185, 0.31, 0.26]);
    let small = c.task.region_centre(&[0.185, 0.155, 0.26]);
    assert!(
        large[0].abs() < 1e-12 && large[1].abs() < 1e-12,
        "{large:?}"
    );
    assert!(
        small[0].abs() < 1e-12 && (small[1] - 0.0775).abs() < 1e-12,
        "{small:?}"
    );
    assert_eq!(c.task.family_of(&[0.18, 0.30, 0.25]), 0);
    assert_eq!(c.task.family_of(&[0.19, 0.16, 0.26]), 1);
    // An older single-box config: one family, one region centre for every box.
    let mut old = c.task.clone();
    old.boxes.clear();
    old.box_size = Some([[0.175, 0.195], [0.29, 0.33], [0.24, 0.27]]);
    old.region_reference = None;
    assert_eq!(old.box_families().len(), 1);
    assert_eq!(old.region_centre(&[0.185, 0.155, 0.26]), [0.0, 0.0]);
    let text = quick_with(
        "region_reference = [0.185, 0.31]",
        "region_reference = [0.185, 0.31]\nbox_size = [[0.1, 0.2], [0.1, 0.2], [0.1, 0.2]]",
    );
    let e = Config::from_toml(&text, "both.toml")
        .unwrap_err()
        .to_string();
    assert!(e.contains("task.box_size"), "{e}");
    let text = quick_with("name = \"small\"", "name = \"large\"");
    let e = Config::from_toml(&text, "twice.toml")
        .unwrap_err()
        .to_string();
    assert!(e.contains("task.boxes") && e.contains("large"), "{e}");
    let text = quick_with("weight = 1.0", "weight = -1.0");
    let e = Config::from_toml(&text, "weight.toml")
        .unwrap_err()
        .to_string();
    assert!(e.contains("task.boxes[0].weight"), "{e}");
}

#[test]
fn a_dilated_mapper_history_needs_its_recent_rows_and_dense_supervision_among_them() {
    let with = |step: usize, recent: Option<usize>, dense: usize| {
        let mut c = Config::profile("quick").unwrap();
        c.mapper.history_step = step;
        c.mapper.history_recent = recent;
        c.mapper.gru.dense_positions = dense;
        Config::from_toml(&toml::to_string(&c).unwrap(), "long.toml")
    };
    assert!(with(8, Some(60), 1).is_ok());
    assert!(with(8, Some(60), 60).is_ok());
    for (step, recent, dense, key) in [
        (0, None, 1, "mapper.history_step"),
        (8, None, 1, "mapper.history_recent"),
        (8, Some(0), 1, "mapper.history_recent"),
        (8, Some(121), 1, "mapper.history_recent"),
        (8, Some(60), 61, "mapper.gru.dense_positions"),
    ] {
        let s = with(step, recent, dense).unwrap_err().to_string();
        assert!(
            s.contains(key) && s.contains("long.toml"),
            "{step} {recent:?} {dense}: {s}"
        );
    }
    // A contiguous window ignores history_recent and lets dense supervision use all H rows.
    assert!(with(1, None, 120).is_ok());
}

/// `teacher.anchor_coef` is one weight or one per stage; `ppo.ema_decay` is off when absent and
/// must lie in [0, 1).
#[test]
fn the_anchor_is_one_weight_or_one_per_stage_and_the_average_decay_is_checked() {
    let c = Config::from_toml(
        &quick_with("anchor_coef = 100.0", "anchor_coef = [30.0, 100.0, 90.0]"),
        "my.toml",
    )
    .unwrap();
    let a = c.teacher.anchor_coef;
    assert_eq!((a.of(0), a.of(1), a.of(2)), (30.0, 100.0, 90.0));
    let q = Config::profile("quick").unwrap();
    assert_eq!(q.teacher.anchor_coef.of(0), q.teacher.anchor_coef.of(2));
    assert_eq!(q.ppo.ema_decay, 0.0);
    for bad in [
        "anchor_coef = [30.0, -1.0, 90.0]",
        "anchor_coef = [30.0, 1.0]",
    ] {
        let e = Config::from_toml(&quick_with("anchor_coef = 100.0", bad), "my.toml");
        assert!(e.unwrap_err().to_string().contains("anchor_coef"), "{bad}");
    }
    let e = Config::from_toml(
        &quick_with("kl_stop = 2.0", "kl_stop = 2.0\nema_decay = 1.0"),
        "my.toml",
    )
    .unwrap_err()
    .to_string();
    assert!(e.contains("ppo.ema_decay"), "{e}");
}

/// `--hysteresis-widths` is checked as the config key is, and a refused change leaves the
/// section as it was.
#[test]
fn hysteresis_widths_overrides_are_checked_and_refused_whole() {
    let mut m = Config::profile("quick").unwrap().mapper;
    let before = m.hysteresis_widths.clone();
    for bad in [vec![0.001; 9], vec![0.001, -0.002], vec![f64::INFINITY]] {
        let e = m.set_hysteresis_widths(bad.clone()).unwrap_err();
        assert!(e.contains("mapper.hysteresis_widths"), "{bad:?}: {e}");
        assert_eq!(m.hysteresis_widths, before);
    }
    m.set_hysteresis_widths(vec![0.001, 0.004]).unwrap();
    assert_eq!(m.hysteresis_widths, [0.001, 0.004]);
    m.set_hysteresis_widths(vec![]).unwrap();
    assert!(m.hysteresis_widths.is_empty());
}

/// `[mapper.gru] encoder` and `head` are optional width lists (absent: a plain GRU).
#[test]
fn the_gru_mappers_encoder_and_head_are_optional_positive_widths() {
    let mut c = Config::profile("quick").unwrap();
    c.mapper.gru.encoder = vec![];
    c.mapper.gru.head = vec![];
    let plain = toml::to_string(&c).unwrap();
    let c = Config::from_toml(&plain, "plain.toml").unwrap();
    assert!(c.mapper.gru.encoder.is_empty() && c.mapper.gru.head.is_empty());
    for (key, bad) in [("encoder", "[64, 0]"), ("head", "[0]")] {
        let mut c = Config::profile("quick").unwrap();
        c.mapper.gru.encoder = vec![];
        c.mapper.gru.head = vec![];
        let text = toml::to_string(&c).unwrap();
        let empty = format!("\n{key} = []\n");
        assert!(text.contains(&empty), "{text}");
        let text = text.replacen(&empty, &format!("\n{key} = {bad}\n"), 1);
        let e = Config::from_toml(&text, "gru.toml")
            .unwrap_err()
            .to_string();
        assert!(
            e.contains(&format!("mapper.gru.{key}")) && e.contains("gru.toml"),
            "{key}: {e}"
        );
    }
}

/// `mapper.joint_weight_power` is 1 in both profiles (the joints weighed as their errors in
/// amperes), 0 when absent, and refused outside [0, 2] or when not a number.
#[test]
fn the_mappers_joint_weight_power_defaults_to_alike_and_is_range_checked() {
    for name in ["quick", "paper"] {
        assert_eq!(
            Config::profile(name).unwrap().mapper.joint_weight_power,
            1.0
        );
    }
    let absent = quick_with("joint_weight_power = 1.0\n", "");
    assert_eq!(
        Config::from_toml(&absent, "my.toml")
            .unwrap()
            .mapper
            .joint_weight_power,
        0.0
    );
    for bad in ["-0.5", "2.5", "nan"] {
        let t = quick_with(
            "joint_weight_power = 1.0",
            &format!("joint_weight_power = {bad}"),
        );
        let e = Config::from_toml(&t, "my.toml").unwrap_err().to_string();
        assert!(e.contains("mapper.joint_weight_power"), "{bad}: {e}");
    }
}

#[test]
fn the_mappers_load_channels_default_to_none_and_are_checked() {
    // Both profiles give the GRU and the Transformer load channels and the MLP none.
    for name in ["quick", "paper"] {
        let m = Config::profile(name).unwrap().mapper;
        assert_eq!(m.load_channel_velocity, 0.002);
        assert_eq!(m.mlp.load_channel_velocity, Some(0.0));
        assert_eq!(m.gru.load_channel_velocity, None);
        assert_eq!(m.transformer.load_channel_velocity, None);
    }
    let shared = "load_channel_velocity = 0.002\n";
    let absent = quick_with(shared, "");
    let m = Config::from_toml(&absent, "my.toml").unwrap().mapper;
    assert_eq!(m.load_channel_velocity, 0.0);
    for bad in ["-0.002", "nan", "inf"] {
        let t = quick_with(shared, &format!("load_channel_velocity = {bad}\n"));
        let e = Config::from_toml(&t, "my.toml").unwrap_err().to_string();
        assert!(e.contains("mapper.load_channel_velocity"), "{bad}: {e}");
    }
    // A model's own value is checked as the shared one is (the MLP's 0.0 replaced).
    for key in ["mlp", "gru", "transformer"] {
        let t = quick_with("load_channel_velocity = 0.0\n", "").replacen(
            &format!("[mapper.{key}]\n"),
            &format!("[mapper.{key}]\nload_channel_velocity = -1.0\n"),
            1,
        );
        let e = Config::from_toml(&t, "my.toml").unwrap_err().to_string();
        assert!(
            e.contains(&format!("mapper.{key}.load_channel_velocity")),
            "{e}"
        );
    }
}
