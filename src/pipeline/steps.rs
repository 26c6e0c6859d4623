//! The steps of `calm pipeline`, in order: each one of calm's own commands with the arguments
//! that chain it to the earlier steps' outputs. A step's arguments may depend on what an earlier
//! step printed (the DAgger run names the student it selected).

use std::path::{Path, PathBuf};

use serde_json::Value;

/// Which teachers the pipeline uses.
#[derive(Debug, Clone, PartialEq)]
pub enum TeacherSource {
    /// The shipped `models/teacher-*` (the default: PPO training takes hours here).
    Reuse,
    /// Train all three (reposition, then grasp and lift from the previous stage's handoff states).
    Train,
}

/// One step: a calm subcommand, the artefact it leaves, and its expected wall time.
pub struct Step {
    pub name: String,
    /// Arguments of `calm` (the subcommand first; `--json` is added).
    pub args: Vec<String>,
    /// A file or folder that must exist after the step (besides its JSON summary).
    pub artefact: Option<PathBuf>,
    /// Expected wall time on this project's 2-core reference machine, quick profile (s): what
    /// the quick pipeline of 2026-12-22 measured (the teachers: `tools/train_teachers.sh`).
    pub estimate_s: f64,
}

/// What the steps are built from.
pub struct Plan<'a> {
    pub out: &'a Path,
    pub profile: &'a str,
    pub teachers: TeacherSource,
    pub effects: &'a Path,
    pub seed: u64,
    /// β per DAgger round (the shipped student's recipe by default).
    pub betas: &'a str,
    pub dagger_episodes: usize,
    pub dagger_epochs: usize,
}

fn s(v: &str) -> String {
    v.to_string()
}

fn p(path: &Path) -> String {
    path.display().to_string()
}

/// The student DAgger selected (from the `dagger` step's summary).
pub fn selected_student(outputs: &[(String, Value)]) -> Option<PathBuf> {
    outputs
        .iter()
        .find(|(n, _)| n == "dagger")
        .and_then(|(_, v)| v["student"].as_str())
        .map(PathBuf::from)
}

impl Plan<'_> {
    fn profile_args(&self) -> Vec<String> {
        vec![s("--profile"), s(self.profile)]
    }

    /// The teacher folders (reposition, grasp, lift).
    pub fn teacher_dirs(&self) -> [String; 3] {
        match self.teachers {
            TeacherSource::Reuse => {
                ["reposition", "grasp", "lift"].map(|t| format!("models/teacher-{t}"))
            }
            TeacherSource::Train => {
                ["reposition", "grasp", "lift"].map(|t| p(&self.out.join("teachers").join(t)))
            }
        }
    }

    /// The steps that do not depend on an earlier step's printed output.
    pub fn steps(&self, outputs: &[(String, Value)]) -> Vec<Step> {
        let o = self.out;
        let pa = self.profile_args();
        let with = |mut a: Vec<String>| {
            a.extend(pa.iter().cloned());
            a
        };
        let mut st = vec![];
        // The teachers first: the task-excitation recordings replay their routed episodes.
        let [tr, tg, tl] = self.teacher_dirs();
        if self.teachers == TeacherSource::Train {
            let hand = |stage: &str| p(&o.join("teachers").join(format!("handoff-{stage}.json")));
            let stages = [
                ("reposition", None, Some("grasp")),
                ("grasp", Some("grasp"), Some("lift")),
                ("lift", Some("lift"), None),
            ];
            for (stage, resets, save) in stages {
                let dir = o.join("teachers").join(stage);
                let mut a = vec![
                    s("train-teacher"),
                    s("--stage"),
                    s(stage),
                    s("--seed"),
                    self.seed.to_string(),
                    s("--resume"),
                    s("--out"),
                    p(&dir),
                ];
                let mut e = vec![
                    s("eval-teacher"),
                    s("--stage"),
                    s(stage),
                    s("--policy"),
                    p(&dir),
                    s("--episodes"),
                    s("1000"),
                    s("--seed"),
                    s("1"),
                ];
                if let Some(r) = resets {
                    a.extend([s("--resets"), hand(r)]);
                    e.extend([s("--resets"), hand(r)]);
                }
                if let Some(h) = save {
                    e.extend([s("--save-handoff"), hand(h)]);
                }
                st.push(Step {
                    name: format!("train-teacher-{stage}"),
                    args: with(a),
                    artefact: Some(dir.clone()),
                    estimate_s: 150.0,
                });
                st.push(Step {
                    name: format!("eval-teacher-{stage}"),
                    args: with(e),
                    artefact: save.map(|h| PathBuf::from(hand(h))),
                    estimate_s: 15.0,
                });
            }
        }
        // The mapper's recordings (docs/MAPPER.md's training set): the random-waypoint seed 7
        // (`paired.mcap`, also the gap diagnosis's data), random seeds 11–16 and task seeds
        // 21–23 with the pipeline's teachers, 10 minutes each. Ten recordings, not one: at the
        // same epoch budget, one 10-minute recording with long holds trained an MLP to 0.0588 A
        // on the test recording 9001 and 0.167 A on the task one; the hundred minutes to
        // 0.0545 and 0.0757 (docs/MAPPER.md).
        let data = o.join("paired.mcap");
        let extra = o.join("mapper-data");
        let mut recordings = vec![("collect-current".to_string(), "random", 7u64, data.clone())];
        for seed in 11..=16 {
            let f = extra.join(format!("random-{seed}.mcap"));
            recordings.push((format!("collect-current-random-{seed}"), "random", seed, f));
        }
        for seed in 21..=23 {
            let f = extra.join(format!("task-{seed}.mcap"));
            recordings.push((format!("collect-current-task-{seed}"), "task", seed, f));
        }
        for (name, excitation, seed, file) in &recordings {
            let mut a = vec![
                s("collect-current"),
                s("--hardware"),
                s("twin"),
                s("--effects"),
                p(self.effects),
                s("--minutes"),
                s("10"),
                s("--seed"),
                seed.to_string(),
                s("--excitation"),
                s(excitation),
                s("--out"),
                p(file),
            ];
            if *excitation == "task" {
                a.extend([s("--teachers"), tr.clone(), tg.clone(), tl.clone()]);
            }
            st.push(Step {
                name: name.clone(),
                args: with(a),
                artefact: Some(file.clone()),
                estimate_s: if *excitation == "task" { 10.0 } else { 5.0 },
            });
        }
        let all: Vec<String> = recordings.iter().map(|r| p(&r.3)).collect();
        let kinds = [
            ("linear", 10.0),
            ("mlp", 260.0),
            ("gru", 1170.0),
            ("transformer", 1450.0),
        ];
        for (k, est) in kinds {
            let dir = o.join("mapper").join(k);
            let mut a = vec![s("train-mapper"), s("--data")];
            a.extend(all.iter().cloned());
            a.extend([
                s("--model"),
                s(k),
                s("--seed"),
                self.seed.to_string(),
                s("--resume"),
                s("--out"),
                p(&dir),
            ]);
            st.push(Step {
                name: format!("train-mapper-{k}"),
                args: with(a),
                artefact: Some(dir.join("metrics.json")),
                estimate_s: est,
            });
        }
        let mut em = vec![s("eval-mapper"), s("--data")];
        em.extend(all.iter().cloned());
        em.push(s("--models"));
        em.extend(kinds.iter().map(|(k, _)| p(&o.join("mapper").join(k))));
        em.extend([
            s("--stride"),
            s("4"),
            s("--plot"),
            p(&o.join("report").join("mapper")),
        ]);
        st.push(Step {
            name: s("eval-mapper"),
            args: em,
            artefact: None,
            estimate_s: 120.0,
        });
        let teachers = [s("--teachers"), tr.clone(), tg.clone(), tl.clone()];
        let mut route = vec![s("route"), s("--episodes"), s("1000"), s("--seed"), s("0")];
        route.extend(teachers.iter().cloned());
        st.push(Step {
            name: s("route"),
            args: with(route),
            artefact: None,
            estimate_s: 30.0,
        });
        let demos = o.join("demos");
        let mut cd = vec![
            s("collect-demos"),
            s("--out"),
            p(&demos),
            s("--mapper"),
            p(&o.join("mapper").join("transformer")),
            s("--seed"),
            self.seed.to_string(),
        ];
        cd.extend(teachers.iter().cloned());
        st.push(Step {
            name: s("collect-demos"),
            args: with(cd),
            artefact: Some(demos.clone()),
            estimate_s: 100.0,
        });
        let student = o.join("student");
        let ao = o.join("student-action-only");
        st.push(Step {
            name: s("train-student"),
            args: with(vec![
                s("train-student"),
                s("--demos"),
                p(&demos),
                s("--resume"),
                s("--out"),
                p(&student),
            ]),
            artefact: Some(student.join("student.json")),
            estimate_s: 55.0,
        });
        st.push(Step {
            name: s("train-student-action-only"),
            args: with(vec![
                s("train-student"),
                s("--demos"),
                p(&demos),
                s("--no-stage-head"),
                s("--resume"),
                s("--out"),
                p(&ao),
            ]),
            artefact: Some(ao.join("student.json")),
            estimate_s: 55.0,
        });
        for (name, dir) in [
            ("eval-bc-action-only", &ao),
            ("eval-bc-stage-aware", &student),
        ] {
            st.push(Step {
                name: s(name),
                args: with(vec![
                    s("eval"),
                    s("--policy"),
                    p(dir),
                    s("--episodes"),
                    s("200"),
                    s("--seed"),
                    s("1"),
                ]),
                artefact: None,
                estimate_s: 20.0,
            });
        }
        let dagger_out = o.join("dagger");
        let mut dg = vec![
            s("dagger"),
            s("--student"),
            p(&student),
            s("--demos"),
            p(&demos),
            s("--out"),
            p(&dagger_out),
            s("--beta"),
            s(self.betas),
            s("--episodes"),
            self.dagger_episodes.to_string(),
            s("--epochs"),
            self.dagger_epochs.to_string(),
            s("--seed"),
            self.seed.to_string(),
        ];
        dg.extend(teachers.iter().cloned());
        let rounds = self.betas.split(',').count() as f64;
        st.push(Step {
            name: s("dagger"),
            args: with(dg),
            artefact: Some(dagger_out.clone()),
            estimate_s: 230.0 * rounds,
        });
        // The steps below use the student DAgger selected.
        // Until DAgger has run they are listed (for the count and the time estimate) without
        // arguments.
        let known = selected_student(outputs);
        let after = st.len();
        let best = known.clone().unwrap_or_default();
        st.push(Step {
            name: s("eval-sim"),
            args: with(vec![
                s("eval"),
                s("--policy"),
                p(&best),
                s("--episodes"),
                s("1000"),
                s("--seed"),
                s("1"),
            ]),
            artefact: None,
            estimate_s: 330.0,
        });
        st.push(Step {
            name: s("eval-twin"),
            args: with(vec![
                s("eval"),
                s("--policy"),
                p(&best),
                s("--hardware"),
                s("twin"),
                s("--effects"),
                p(self.effects),
                s("--episodes"),
                s("300"),
                s("--seed"),
                s("2"),
            ]),
            artefact: None,
            estimate_s: 25.0,
        });
        st.push(Step {
            name: s("deploy-twin"),
            args: with(vec![
                s("demo"),
                s("--policy"),
                p(&best),
                s("--effects"),
                p(self.effects),
                s("--episodes"),
                s("20"),
                s("--seed"),
                s("300"),
                s("--out"),
                p(&o.join("deploy")),
            ]),
            artefact: Some(o.join("deploy").join("report.md")),
            estimate_s: 320.0,
        });
        let mut gap = vec![
            s("gap"),
            s("diagnose"),
            s("--data"),
            p(&data),
            s("--policy"),
            p(&best),
            s("--episodes"),
            s("300"),
            s("--seed"),
            s("2"),
            s("--report"),
            p(&o.join("gap")),
        ];
        gap.extend([
            s("--close-loop"),
            s("--demos"),
            p(&demos),
            s("--prior-rounds"),
            p(&dagger_out),
        ]);
        gap.extend(teachers.iter().cloned());
        st.push(Step {
            name: s("gap-diagnose"),
            args: with(gap),
            artefact: Some(o.join("gap").join("task_gap.md")),
            estimate_s: 2400.0,
        });
        if known.is_none() {
            for step in &mut st[after..] {
                step.args.clear();
            }
        }
        st
    }
}
