//! `calm pipeline`'s orchestration: steps in order, each chained to the earlier outputs; a failed
//! (or killed) step stops the run and leaves no summary; a rerun skips every finished step and
//! continues at the failed one. The steps are run by a stand-in for the calm binary (a shell
//! script that records its calls and leaves each step's artefact), so the test is about the
//! orchestration, not the hours of training behind the real steps.

use std::path::Path;

use calm::pipeline::{run_pipeline, PipelineJob, Plan, TeacherSource};

const FAKE: &str = r#"#!/usr/bin/env bash
# Stand-in for calm: records the call, fails when OUT/fail names the subcommand, leaves the
# artefact of --out (and --report), prints a JSON summary.
out_root="$PIPELINE_OUT"
echo "$*" >> "$out_root/calls.txt"
if [ -f "$out_root/fail" ] && [ "$(cat "$out_root/fail")" = "$1" ]; then echo "failing $1" >&2; exit 3; fi
sub="$1"; prev=""; out=""; report=""
for a in "$@"; do
  [ "$prev" = "--out" ] && out="$a"
  [ "$prev" = "--report" ] && report="$a"
  prev="$a"
done
if [ -n "$out" ]; then
  case "$out" in
    *.mcap) mkdir -p "$(dirname "$out")"; echo x > "$out" ;;
    *) mkdir -p "$out"; echo '{}' > "$out/metrics.json"; echo '{}' > "$out/student.json"; echo r > "$out/report.md" ;;
  esac
fi
[ -n "$report" ] && mkdir -p "$report" && echo t > "$report/task_gap.md"
case "$sub" in
  dagger) echo "{\"student\": \"$out/student-3\"}" ;;
  *) echo '{"episodes": 10, "successes": 5, "success_rate": 0.5, "success_ci95": [0.2, 0.8], "reached": {"reposition": 1.0, "grasp": 0.8, "lift": 0.5}}' ;;
esac
"#;

fn calls(out: &Path) -> Vec<String> {
    std::fs::read_to_string(out.join("calls.txt"))
        .unwrap_or_default()
        .lines()
        .map(String::from)
        .collect()
}

#[test]
fn a_failed_step_stops_the_pipeline_and_a_rerun_continues_there() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("run");
    std::fs::create_dir_all(&out).unwrap();
    let exe = dir.path().join("fake-calm");
    std::fs::write(&exe, FAKE.replace("$PIPELINE_OUT", out.to_str().unwrap())).unwrap();
    #[cfg(unix)]
    {
        use std::os::unix::fs::PermissionsExt;
        std::fs::set_permissions(&exe, std::fs::Permissions::from_mode(0o755)).unwrap();
    }
    let effects = Path::new(env!("CARGO_MANIFEST_DIR")).join("configs/effects/ur7e-default.toml");
    let job = PipelineJob {
        plan: Plan {
            out: &out,
            profile: "quick",
            teachers: TeacherSource::Reuse,
            effects: &effects,
            seed: 0,
            betas: "0.5,0",
            dagger_episodes: 4,
            dagger_epochs: 1,
        },
        exe,
    };
    // The first run fails at collect-demos: everything before it ran once, nothing after.
    std::fs::write(out.join("fail"), "collect-demos").unwrap();
    let e = run_pipeline(&job, |_| {}).unwrap_err().to_string();
    assert!(e.contains("collect-demos") && e.contains("failed"), "{e}");
    let first = calls(&out);
    let subs: Vec<&str> = first.iter().map(|c| c.split(' ').next().unwrap()).collect();
    assert_eq!(
        subs,
        [
            "collect-current",
            "collect-current",
            "collect-current",
            "collect-current",
            "collect-current",
            "collect-current",
            "collect-current",
            "collect-current",
            "collect-current",
            "collect-current",
            "train-mapper",
            "train-mapper",
            "train-mapper",
            "train-mapper",
            "eval-mapper",
            "route",
            "collect-demos"
        ]
    );
    assert!(!out.join("logs/collect-demos.json").exists());
    // The mappers train on ten recordings: random seeds 7 and 11–16, task seeds 21–23 (the
    // task ones replaying the pipeline's teachers).
    let tasks: Vec<&String> = first
        .iter()
        .filter(|c| c.starts_with("collect-current") && c.contains("--excitation task"))
        .collect();
    assert_eq!(tasks.len(), 3, "{first:?}");
    assert!(tasks
        .iter()
        .all(|c| c.contains("--teachers models/teacher-reposition")));
    let tm = first
        .iter()
        .find(|c| c.starts_with("train-mapper"))
        .unwrap();
    assert_eq!(tm.matches(".mcap").count(), 10, "{tm}");
    assert!(
        tm.contains("mapper-data/task-23.mcap") && tm.contains("paired.mcap"),
        "{tm}"
    );
    // The demonstrations use the pipeline's own Transformer mapper and the shipped teachers.
    let cd = first.last().unwrap();
    assert!(cd.contains(&format!(
        "--mapper {}",
        out.join("mapper/transformer").display()
    )));
    assert!(cd
        .contains("--teachers models/teacher-reposition models/teacher-grasp models/teacher-lift"));
    // The rerun skips the finished steps and goes on from collect-demos to the end.
    std::fs::remove_file(out.join("fail")).unwrap();
    let s = run_pipeline(&job, |_| {}).unwrap();
    let second: Vec<String> = calls(&out).into_iter().skip(first.len()).collect();
    assert!(second[0].starts_with("collect-demos"), "{second:?}");
    assert!(second.iter().all(|c| !c.starts_with("train-mapper")));
    let skipped = s.steps.iter().filter(|r| r.status == "skipped").count();
    assert_eq!(skipped, 16, "{:?}", s.steps);
    // Later steps take the student DAgger selected.
    let best = out.join("dagger/student-3").display().to_string();
    let evals: Vec<&String> = second.iter().filter(|c| c.contains(&best)).collect();
    assert!(evals.len() >= 4, "{second:?}");
    assert!(second
        .iter()
        .any(|c| c.starts_with("gap diagnose") && c.contains("--close-loop")));
    let report = std::fs::read_to_string(&s.report).unwrap();
    assert!(report.contains("## The student ablations"), "{report}");
    assert!(out.join("report/fig6b.png").is_file());
    // A third run has nothing left to do.
    let before = calls(&out).len();
    let s = run_pipeline(&job, |_| {}).unwrap();
    assert_eq!(calls(&out).len(), before);
    assert!(s.steps.iter().all(|r| r.status == "skipped"));
    // A skipped step still reports how long the run that completed it took.
    assert!(
        s.steps.iter().all(|r| r.ran_s.is_some_and(|t| t >= 0.0)),
        "{:?}",
        s.steps
    );
    // The same OUT under another plan (here another seed) is refused at the first step whose
    // command changed, naming both commands, instead of reusing outputs of the other plan.
    let other = PipelineJob {
        plan: Plan {
            seed: 1,
            ..job.plan
        },
        exe: job.exe.clone(),
    };
    let e = run_pipeline(&other, |_| {}).unwrap_err().to_string();
    assert!(
        e.contains("step train-mapper-linear")
            && e.contains("another command")
            && e.contains("--seed 1"),
        "{e}"
    );
    assert_eq!(calls(&out).len(), before, "nothing ran");
}
