//! The binaries as a user runs them: bad input exits non-zero with a one-line error naming the
//! file and never panics; a small run trains, checkpoints, resumes and renders.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

fn scratch(name: &str) -> PathBuf {
    let dir = Path::new(env!("CARGO_TARGET_TMPDIR")).join(format!("cli-{name}"));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

fn command(bin: &str) -> Command {
    Command::new(match bin {
        "train" => env!("CARGO_BIN_EXE_train"),
        "render" => env!("CARGO_BIN_EXE_render"),
        "wgnerf" => env!("CARGO_BIN_EXE_wgnerf"),
        _ => env!("CARGO_BIN_EXE_bench"),
    })
}

fn run(bin: &str, args: &[&str]) -> Output {
    command(bin).args(args).output().expect("binary runs")
}

/// Exits with 1, names `file` and says `problem` in stderr, without a panic.
fn refused(out: &Output, file: &str, problem: &str) {
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(1), "exit code, stderr:\n{err}");
    assert!(!err.contains("panicked"), "panicked:\n{err}");
    let line =
        err.lines().find(|l| l.starts_with("error: ")).unwrap_or_else(|| panic!("no error line in:\n{err}"));
    assert!(line.contains(file), "'{line}' does not name '{file}'");
    assert!(line.contains(problem), "'{line}' does not say '{problem}'");
}

#[test]
fn missing_dataset_path() {
    let d = scratch("missing");
    let out = run(
        "train",
        &["--data", d.join("nowhere").to_str().unwrap(), "--out", d.join("run/a/b").to_str().unwrap()],
    );
    refused(&out, "nowhere", "No such file");
    assert!(!d.join("run").exists(), "a failed start leaves no --out folder of its own making");
}

#[test]
fn unknown_layout() {
    let d = scratch("unknown");
    std::fs::create_dir_all(d.join("data")).unwrap();
    let out =
        run("train", &["--data", d.join("data").to_str().unwrap(), "--out", d.join("run").to_str().unwrap()]);
    refused(&out, "data", "unknown layout");
}

#[test]
fn corrupt_dataset_file() {
    let d = scratch("corrupt");
    let data = d.join("data");
    std::fs::create_dir_all(data.join("pose")).unwrap();
    std::fs::write(data.join("intrinsics.txt"), "0 2 2 0.\n4 4\n").unwrap();
    std::fs::write(data.join("pose/0_train_0000.txt"), "1 0 0 0 0 1 0 0 0 0 1 4 0 0 0 1").unwrap();
    let out = run("train", &["--data", data.to_str().unwrap(), "--out", d.join("run").to_str().unwrap()]);
    refused(&out, "intrinsics.txt", "focal length must be positive");
}

#[test]
fn bad_checkpoints() {
    let d = scratch("ckpt");
    let empty = d.join("empty.wgnerf");
    std::fs::write(&empty, b"").unwrap();
    let out =
        run("render", &["--checkpoint", empty.to_str().unwrap(), "--out", d.join("r").to_str().unwrap()]);
    refused(&out, "empty.wgnerf", "empty file");
    let foreign = d.join("foreign.wgnerf");
    std::fs::write(&foreign, b"PK\x03\x04 this is a zip file, not a checkpoint").unwrap();
    let out =
        run("render", &["--checkpoint", foreign.to_str().unwrap(), "--out", d.join("r").to_str().unwrap()]);
    refused(&out, "foreign.wgnerf", "not a wgnerf checkpoint");
    let out = run(
        "render",
        &["--checkpoint", d.join("none").to_str().unwrap(), "--out", d.join("r").to_str().unwrap()],
    );
    refused(&out, "none", "No such file");
}

#[test]
fn resume_without_a_run() {
    let d = scratch("noresume");
    let out = run("train", &["--resume", "--out", d.to_str().unwrap()]);
    refused(&out, d.to_str().unwrap(), "holds no run (no config.json)");
}

#[test]
fn no_adapter_says_how_to_get_one() {
    let d = scratch("no-adapter");
    // The Vulkan loader finds no driver; wgnerf uses no other backend on Linux.
    let out = command("train")
        .args(["--out", d.to_str().unwrap(), "--steps", "1"])
        .env("VK_DRIVER_FILES", "/nonexistent/icd.json")
        .env("VK_ICD_FILENAMES", "/nonexistent/icd.json")
        .output()
        .unwrap();
    refused(&out, "mesa-vulkan-drivers", "no GPU adapter found");
}

#[test]
fn unknown_adapter_name_lists_the_adapters() {
    let d = scratch("adapter-name");
    let out = run("train", &["--out", d.to_str().unwrap(), "--adapter", "no-such-gpu"]);
    refused(&out, "no-such-gpu", "available:");
    assert!(std::fs::read_dir(&d).unwrap().next().is_none(), "a failed start leaves the folder as it was");
}

#[test]
fn invalid_flag_values() {
    let d = scratch("flags");
    let out = run("train", &["--model", "seed", "--hidden", "12", "--out", d.to_str().unwrap()]);
    refused(&out, "--hidden 12", "multiple of 8");
    // Finite, but beyond what the kernels hold.
    refused(&run("train", &["--lr", "1e39", "--out", d.to_str().unwrap()]), "--lr", "at most 10");
    let out = run("train", &["--hash-finest-res", "4294967295", "--out", d.to_str().unwrap()]);
    refused(&out, "--hash-finest-res", "and 262144");
    let file = d.join("afile");
    std::fs::write(&file, "mine").unwrap();
    refused(
        &run("train", &["--out", file.to_str().unwrap(), "--steps", "1"]),
        "afile",
        "is a file, not a folder",
    );
    // Data flags without data would be ignored on the built-in scene.
    for flag in [["--downscale", "2"], ["--holdout-every", "3"], ["--format", "nsvf"]] {
        let out = run("train", &[&flag[..], &["--out", d.join("builtin").to_str().unwrap()]].concat());
        refused(&out, flag[0], "applies to a dataset folder");
    }
}

/// Flags clap refuses are told on one line naming the flag, with exit code 2; a negative
/// number is a value, so that the range check names it.
#[test]
fn clap_errors_are_one_line() {
    for (bin, args, says) in [
        ("train", &["--steps", "abc"][..], "'--steps <STEPS>'"),
        ("render", &["--bogus"], "'--bogus'"),
        ("wgnerf", &["trian"], "a similar subcommand exists: 'train'"),
        ("wgnerf", &["render", "--checkpoint"], "'--checkpoint <RUN_DIR_OR_FILE>'"),
        ("bench", &["--reps", "x"], "'--reps <REPS>'"),
    ] {
        let out = run(bin, args);
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{bin} {args:?}: exit code, stderr:\n{err}");
        assert_eq!(err.lines().count(), 1, "{bin} {args:?}: not one line:\n{err}");
        assert!(
            err.starts_with("error: ") && err.contains(says),
            "{bin} {args:?}: '{err}' does not say {says}"
        );
    }
    refused(&run("train", &["--lr", "-1"]), "--lr -1", "must be positive");
    let out = run("bench", &["--model", "ngp", "--render-size", "16"]);
    refused(&out, "--render-size", "applies to --model seed");
    let help = run("train", &["--help"]);
    assert!(help.status.success() && help.stdout.len() > 1000, "--help prints the help");
    // A bare `wgnerf` prints its help whole (clap's exit code 2).
    let bare = run("wgnerf", &[]);
    let text = String::from_utf8_lossy(&bare.stderr);
    assert!(text.lines().count() > 5 && text.contains("prepare"), "bare wgnerf: {text}");
    let out = run("render", &["--out", "x"]);
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("were not provided: --checkpoint"), "{err}");
}

/// `bench --json` writes a new report and over its own, never over a user's file.
#[test]
fn bench_writes_over_its_own_reports_only() {
    let d = scratch("bench-json");
    let report = d.join("bench.json");
    let args = ["--kernels-only", "--reps", "1", "--warmup", "0", "--matmul-rows", "64", "--hidden", "16"];
    let json = report.to_str().unwrap();
    for _ in 0..2 {
        ok(&run("bench", &[&args[..], &["--json", json]].concat()));
        assert!(read_json(&report)["yardstick"]["gflops"].is_number());
    }
    let mine = d.join("mine.json");
    std::fs::write(&mine, "{\"yardstick\": 1}").unwrap();
    let out = run("bench", &[&args[..], &["--json", mine.to_str().unwrap()]].concat());
    refused(&out, "mine.json", "did not write");
    assert_eq!(std::fs::read_to_string(&mine).unwrap(), "{\"yardstick\": 1}");
    // A folder, or a folder that is not there, before anything is measured.
    refused(&run("bench", &[&args[..], &["--json", d.to_str().unwrap()]].concat()), "bench-json", "a folder");
    let lost = d.join("nowhere/b.json");
    refused(
        &run("bench", &[&args[..], &["--json", lost.to_str().unwrap()]].concat()),
        "b.json",
        "does not exist",
    );
}

/// A run's config.json edited by hand is held to the flags' rules on --resume, naming the
/// file; render's depth range is checked for every model.
#[test]
fn edited_run_configs_and_depth_ranges_are_refused() {
    let d = scratch("edited-config");
    ok(&tiny(&d, &[]));
    let path = d.join("config.json");
    let mut config = read_json(&path);
    config["schedule"]["max_seconds"] = serde_json::json!(-3.0);
    std::fs::write(&path, config.to_string()).unwrap();
    refused(
        &tiny(&d, &["--resume", "--steps", "3"]),
        "config.json",
        "max_seconds -3 must be a positive number",
    );
    config["schedule"]["max_seconds"] = serde_json::Value::Null;
    config["data"]["downscale"] = serde_json::json!(0);
    std::fs::write(&path, config.to_string()).unwrap();
    refused(&tiny(&d, &["--resume", "--steps", "3"]), "config.json", "data.downscale 0");
    config["data"]["downscale"] = serde_json::json!(1);
    std::fs::write(&path, config.to_string()).unwrap();
    let out = d.join("renders");
    #[rustfmt::skip]
    let args = [
        "--checkpoint", d.to_str().unwrap(), "--split", "val", "--limit", "1", "--near", "10", "--far", "1",
        "--out", out.to_str().unwrap(),
    ];
    refused(&run("render", &args), "--near 10 and --far 1", "0 <= near < far");
}

fn read_json(p: &Path) -> serde_json::Value {
    serde_json::from_str(&std::fs::read_to_string(p).unwrap_or_else(|e| panic!("{}: {e}", p.display())))
        .unwrap()
}

/// A tiny run on the built-in scene: every file of the run folder, then resume, then render.
#[test]
fn train_resume_render() {
    let d = scratch("run");
    let run_dir = d.join("run");
    let r = run_dir.to_str().unwrap();
    let small = [
        "--model",
        "seed",
        "--hidden",
        "16",
        "--layers",
        "2",
        "--skip",
        "1",
        "--batch-rays",
        "64",
        "--samples",
        "8",
    ];
    let mut args = vec!["--out", r, "--steps", "4", "--eval-every", "2", "--log-every", "1"];
    args.extend_from_slice(&small);
    let out = run("train", &args);
    assert!(out.status.success(), "train failed:\n{}", String::from_utf8_lossy(&out.stderr));
    for f in [
        "config.json",
        "log.jsonl",
        "checkpoint.wgnerf",
        "eval_000002.png",
        "eval_000004.png",
        "psnr.png",
        "summary.json",
    ] {
        assert!(run_dir.join(f).is_file(), "{f} missing");
    }
    let log: Vec<serde_json::Value> = std::fs::read_to_string(run_dir.join("log.jsonl"))
        .unwrap()
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    assert_eq!(log.len(), 4, "one record per logged step");
    for key in ["step", "loss", "train_psnr", "elapsed_s"] {
        assert!(log.iter().all(|r| r.get(key).is_some()), "every record has {key}");
    }
    assert!(log[1].get("val_psnr").is_some() && log[0].get("val_psnr").is_none(), "val_psnr at evaluations");
    let summary = read_json(&run_dir.join("summary.json"));
    assert_eq!(summary["step"], 4);
    assert!(summary["val_psnr"].as_f64().unwrap() > 5.0);

    // A folder holding a run is not started over by accident.
    let out = run("train", &args);
    refused(&out, r, "already holds a run");
    assert!(run_dir.join("checkpoint.wgnerf").is_file(), "refusing kept the run");

    // Math flags are refused on resume; the schedule may grow.
    let out = run("train", &["--resume", "--out", r, "--hidden", "32"]);
    assert_eq!(out.status.code(), Some(1));
    let out = run("train", &["--resume", "--out", r, "--steps", "6"]);
    assert!(out.status.success(), "resume failed:\n{}", String::from_utf8_lossy(&out.stderr));
    assert_eq!(read_json(&run_dir.join("summary.json"))["step"], 6);
    let steps: Vec<u64> = std::fs::read_to_string(run_dir.join("log.jsonl"))
        .unwrap()
        .lines()
        .map(|l| serde_json::from_str::<serde_json::Value>(l).unwrap()["step"].as_u64().unwrap())
        .collect();
    assert_eq!(steps, [1, 2, 3, 4, 5, 6]);

    let renders = d.join("renders");
    let out = run(
        "render",
        &["--checkpoint", r, "--split", "test", "--limit", "2", "--out", renders.to_str().unwrap()],
    );
    assert!(out.status.success(), "render failed:\n{}", String::from_utf8_lossy(&out.stderr));
    for f in [
        "2_test_0000.png",
        "2_test_0000_depth.png",
        "2_test_0001.png",
        "2_test_0000_depth16.png",
        "2_test_0000_depth.json",
        "metrics.json",
    ] {
        assert!(renders.join(f).is_file(), "{f} missing");
    }
    let table = String::from_utf8_lossy(&out.stdout);
    assert!(table.contains("mean"), "PSNR table printed:\n{table}");
    // Another resolution: intrinsics scale, no PSNR against ground truth of another size.
    let out = run(
        "render",
        &[
            "--checkpoint",
            r,
            "--views",
            "2_test_0003",
            "--width",
            "40",
            "--height",
            "30",
            "--out",
            renders.to_str().unwrap(),
        ],
    );
    assert!(out.status.success(), "render failed:\n{}", String::from_utf8_lossy(&out.stderr));
    let img = image::open(renders.join("2_test_0003.png")).unwrap();
    assert_eq!((img.width(), img.height()), (40, 30));
    let out =
        run("render", &["--checkpoint", r, "--near", "5", "--far", "2", "--out", renders.to_str().unwrap()]);
    refused(&out, "--near 5", "near < far");
    // NaN passes every comparison: clap refuses it (usage errors exit with 2).
    let out = run("render", &["--checkpoint", r, "--near", "NaN", "--out", renders.to_str().unwrap()]);
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{err}");
    assert!(err.contains("--near") && err.contains("not a finite number"), "{err}");

    // --overwrite starts a new run there, without the old run's files.
    let mut args = vec!["--out", r, "--overwrite", "--steps", "2", "--eval-every", "2"];
    args.extend_from_slice(&small);
    let out = run("train", &args);
    assert!(out.status.success(), "overwrite failed:\n{}", String::from_utf8_lossy(&out.stderr));
    assert_eq!(read_json(&run_dir.join("summary.json"))["step"], 2);
    assert!(!run_dir.join("eval_000004.png").exists(), "the old run's pictures are gone");
}

/// The smallest training run: a few milliseconds a step on a CPU rasterizer.
const TINY: [&str; 12] = [
    "--model",
    "seed",
    "--batch-rays",
    "64",
    "--samples",
    "8",
    "--hidden",
    "16",
    "--layers",
    "2",
    "--skip",
    "1",
];

/// `train` of a tiny run into `out` (2 steps, an evaluation at step 2 unless `extra` says).
fn tiny_args<'a>(out: &'a Path, extra: &[&'a str]) -> Vec<&'a str> {
    let mut args = vec!["--out", out.to_str().unwrap()];
    args.extend_from_slice(&TINY);
    args.extend_from_slice(extra);
    for (flag, value) in [("--steps", "2"), ("--eval-every", "2")] {
        if !extra.contains(&flag) {
            args.extend([flag, value]);
        }
    }
    args
}

fn tiny(out: &Path, extra: &[&str]) -> Output {
    run("train", &tiny_args(out, extra))
}

fn ok(out: &Output) -> String {
    let err = String::from_utf8_lossy(&out.stderr).into_owned();
    assert!(out.status.success(), "failed:\n{err}");
    err
}

/// A tiny NSVF dataset: two 16x12 training views and one held-out view.
fn dataset(dir: &Path) {
    std::fs::create_dir_all(dir.join("pose")).unwrap();
    std::fs::create_dir_all(dir.join("rgb")).unwrap();
    std::fs::write(dir.join("intrinsics.txt"), "20.0 8.0 6.0 0.\n0. 0. 0.\n0.\n1.\n16 12\n").unwrap();
    for n in ["0_train_0000", "0_train_0001", "1_val_0000"] {
        std::fs::write(dir.join("pose").join(format!("{n}.txt")), "1 0 0 0\n0 -1 0 0\n0 0 -1 4\n0 0 0 1\n")
            .unwrap();
        image::RgbaImage::from_pixel(16, 12, image::Rgba([200, 100, 50, 255]))
            .save(dir.join("rgb").join(format!("{n}.png")))
            .unwrap();
    }
}

#[test]
fn a_live_lock_refuses_a_second_train() {
    let d = scratch("lock");
    std::fs::write(d.join("train.lock"), format!("{}\n", std::process::id())).unwrap();
    let out = tiny(&d, &[]);
    refused(&out, "train.lock", &format!("another train (pid {})", std::process::id()));
    assert!(d.join("train.lock").is_file(), "the other train's lock stays");
    assert_eq!(std::fs::read_dir(&d).unwrap().count(), 1, "nothing written beside it");
}

#[test]
fn a_stale_lock_is_taken_over() {
    let d = scratch("stale-lock");
    let mut gone = Command::new("true").spawn().unwrap();
    gone.wait().unwrap();
    std::fs::write(d.join("train.lock"), format!("{}\n", gone.id())).unwrap();
    let err = ok(&tiny(&d, &[]));
    assert!(err.contains("taking over the lock"), "no message:\n{err}");
    assert!(!d.join("train.lock").exists(), "the lock goes with the run");
    assert!(d.join("checkpoint.wgnerf").is_file());
}

#[test]
fn foreign_files_are_refused_and_kept() {
    let d = scratch("foreign");
    let mine = [("notes.txt", "notes"), ("config.json", "{\"mine\": 1}"), ("summary.json", "my summary")];
    std::fs::write(d.join("notes.txt"), "notes").unwrap();
    refused(&tiny(&d, &[]), "(notes.txt)", "holds files no wgnerf run wrote");
    for (f, text) in mine {
        std::fs::write(d.join(f), text).unwrap();
    }
    for overwrite in [&[][..], &["--overwrite"]] {
        refused(&tiny(&d, overwrite), "config.json, summary.json", "a run would overwrite");
    }
    for (f, text) in mine {
        assert_eq!(std::fs::read_to_string(d.join(f)).unwrap(), text, "{f} untouched");
    }
    assert!(!d.join("train.lock").exists(), "an error removes the lock");
}

#[test]
fn overwrite_deletes_only_the_runs_files() {
    let d = scratch("overwrite-foreign");
    ok(&tiny(&d, &["--steps", "4"]));
    assert!(d.join("eval_000004.png").is_file());
    std::fs::write(d.join("notes.txt"), "notes").unwrap();
    refused(&tiny(&d, &[]), d.to_str().unwrap(), "already holds a run");
    ok(&tiny(&d, &["--overwrite"]));
    assert_eq!(std::fs::read_to_string(d.join("notes.txt")).unwrap(), "notes");
    assert!(!d.join("eval_000004.png").exists(), "the old run's files are gone");
    assert_eq!(read_json(&d.join("summary.json"))["step"], 2);
    // An edited manifest naming paths, not run files, points --overwrite nowhere outside.
    let outside = scratch("overwrite-outside");
    let victim = outside.join("victim.txt");
    std::fs::write(&victim, "mine").unwrap();
    let mut manifest = std::fs::read_to_string(d.join(".wgnerf-run")).unwrap();
    manifest.push_str(&format!("../overwrite-outside/victim.txt\n{}\neval_/../../x.png\n", victim.display()));
    std::fs::write(d.join(".wgnerf-run"), manifest).unwrap();
    ok(&tiny(&d, &["--overwrite"]));
    assert_eq!(std::fs::read_to_string(&victim).unwrap(), "mine", "a file outside the run folder");
}

/// A render replaces its own files in --out, and never files it did not write (a dataset's
/// images, a user's): those are refused, named, and kept; so is a --video file.
#[test]
fn render_overwrites_only_its_own_files() {
    let d = scratch("render-own");
    let run_dir = d.join("run");
    ok(&tiny(&run_dir, &[]));
    let out = d.join("out");
    let render = |extra: &[&str]| {
        let args = ["--checkpoint", run_dir.to_str().unwrap(), "--split", "val", "--limit", "1"];
        run("render", &[&args[..], &["--out", out.to_str().unwrap()], extra].concat())
    };
    ok(&render(&[]));
    // Again into the same folder: its own files are replaced.
    ok(&render(&[]));
    let theirs = d.join("theirs");
    std::fs::create_dir_all(&theirs).unwrap();
    std::fs::write(theirs.join("metrics.json"), "mine").unwrap();
    let args = ["--checkpoint", run_dir.to_str().unwrap(), "--split", "val", "--limit", "1"];
    refused(
        &run("render", &[&args[..], &["--out", theirs.to_str().unwrap()]].concat()),
        "metrics.json",
        "no render wrote",
    );
    assert_eq!(std::fs::read_to_string(theirs.join("metrics.json")).unwrap(), "mine");
    let video = theirs.join("orbit.gif");
    std::fs::write(&video, "mine").unwrap();
    #[rustfmt::skip]
    let orbit = [
        "--checkpoint", run_dir.to_str().unwrap(), "--orbit", "2", "--width", "8", "--height", "8",
        "--out", out.to_str().unwrap(), "--video", video.to_str().unwrap(),
    ];
    refused(&run("render", &orbit), "orbit.gif", "no render wrote");
    assert_eq!(std::fs::read_to_string(&video).unwrap(), "mine");
}

/// --resume guards what --out holds: a foreign file of a future picture's name is refused and
/// kept, a link in place of a run file is not written through, a checkpoint that is gone is
/// not started over, and a run stopped before its first checkpoint starts again at step 0.
#[test]
fn resume_keeps_foreign_files_and_restarts_without_a_checkpoint() {
    let d = scratch("resume-guards");
    ok(&tiny(&d, &["--steps", "2", "--eval-every", "2"]));
    std::fs::write(d.join("eval_000004.png"), "mine").unwrap();
    let resume = |steps: &str| tiny(&d, &["--resume", "--steps", steps, "--eval-every", "2"]);
    refused(&resume("4"), "eval_000004.png", "a run would overwrite");
    assert_eq!(std::fs::read_to_string(d.join("eval_000004.png")).unwrap(), "mine");
    std::fs::remove_file(d.join("eval_000004.png")).unwrap();
    let target = scratch("resume-guards-target").join("log.txt");
    std::fs::write(&target, "mine").unwrap();
    std::fs::remove_file(d.join("log.jsonl")).unwrap();
    std::os::unix::fs::symlink(&target, d.join("log.jsonl")).unwrap();
    refused(&resume("4"), "log.jsonl", "is a symbolic link");
    assert_eq!(std::fs::read_to_string(&target).unwrap(), "mine", "written through a link");
    std::fs::remove_file(d.join("log.jsonl")).unwrap();
    // A checkpoint the run wrote and that is gone is not started over.
    std::fs::rename(d.join("checkpoint.wgnerf"), d.join("moved.wgnerf")).unwrap();
    refused(&resume("3"), "checkpoint.wgnerf", "it is gone");
    // One it never wrote (killed before it): the manifest does not list it.
    std::fs::remove_file(d.join("moved.wgnerf")).unwrap();
    let manifest = std::fs::read_to_string(d.join(".wgnerf-run")).unwrap();
    let unlisted: String =
        manifest.lines().filter(|l| !l.starts_with("checkpoint.wgnerf")).map(|l| format!("{l}\n")).collect();
    std::fs::write(d.join(".wgnerf-run"), unlisted).unwrap();
    let err = ok(&resume("3"));
    assert!(err.contains("stopped before its first checkpoint: starting it again at step 0"), "{err}");
    assert_eq!(read_json(&d.join("summary.json"))["step"], 3);
    // A run already past --steps says so.
    let err = ok(&resume("2"));
    assert!(err.contains("the run is at step 3, its --steps 2: no step to train"), "{err}");
}

/// SIGTERM and SIGINT stop after the current step, checkpoint, say how to resume and exit
/// with 128 + the signal.
#[test]
fn signals_checkpoint_and_exit_128_plus_the_signal() {
    use std::io::BufRead;
    for (signal, code, name) in [("-TERM", 143, "SIGTERM"), ("-INT", 130, "SIGINT")] {
        let d = scratch(&format!("signal{signal}"));
        let args = tiny_args(&d, &["--steps", "1000000", "--log-every", "1", "--save-every", "0"]);
        let mut child = command("train")
            .args(&args)
            .stdout(std::process::Stdio::piped())
            .stderr(std::process::Stdio::piped())
            .spawn()
            .unwrap();
        let mut stderr = std::io::BufReader::new(child.stderr.take().unwrap());
        let mut line = String::new();
        while !line.starts_with("step ") {
            line.clear();
            assert!(stderr.read_line(&mut line).unwrap() > 0, "train ended before its first log line");
        }
        let killed = Command::new("kill").args([signal, &child.id().to_string()]).status().unwrap();
        assert!(killed.success());
        let out = child.wait_with_output().unwrap();
        assert_eq!(out.status.code(), Some(code), "{name}");
        let said = String::from_utf8_lossy(&out.stdout);
        assert!(said.contains(name) && said.contains("--resume"), "no resumable message:\n{said}");
        assert!(d.join("checkpoint.wgnerf").is_file(), "checkpointed");
        assert!(!d.join("train.lock").exists());
        assert!(!d.join("summary.json").exists(), "a stopped run is not finished");
    }
}

#[test]
fn bad_numbers_are_refused() {
    let d = scratch("numbers");
    for (flag, value, problem) in [
        ("--near", "NaN", "finite"),
        ("--far", "inf", "finite"),
        ("--max-seconds", "0", "positive"),
        ("--max-seconds", "NaN", "finite"),
        ("--background", "2", "grey level in [0, 1]"),
        ("--distortion-loss", "-0.5", "non-negative"),
        ("--sparsity-loss", "NaN", "finite number"),
        ("--weight-decay", "-0.5", "non-negative"),
        ("--max-samples-per-ray", "0", "between 1 and 4096"),
        ("--huber-delta", "0", "positive"),
    ] {
        refused(&tiny(&d, &[flag, value]), &format!("{flag} {value}"), problem);
    }
    let cfg = d.join("nan.toml");
    std::fs::write(&cfg, "near = nan\n").unwrap();
    refused(&tiny(&d, &["--config", cfg.to_str().unwrap()]), "nan.toml: --near NaN", "finite");
    let cfg = d.join("typo.toml");
    std::fs::write(&cfg, "hiden = 16\n").unwrap();
    refused(&tiny(&d, &["--config", cfg.to_str().unwrap()]), "typo.toml", "unknown field `hiden`");
    assert_eq!(std::fs::read_dir(&d).unwrap().count(), 2, "nothing written but the config files");
}

#[test]
fn max_seconds_ends_the_run_early() {
    let d = scratch("max-seconds");
    ok(&tiny(&d, &["--steps", "100000", "--max-seconds", "0.5"]));
    let summary = read_json(&d.join("summary.json"));
    assert_eq!(summary["timed_out"], true);
    assert!(summary["step"].as_u64().unwrap() < 100000);
    assert!(summary["wall_seconds"].as_f64().unwrap() >= summary["seconds"].as_f64().unwrap());
    assert!(summary["command"].as_array().unwrap().iter().any(|a| a == "--max-seconds"));
    assert_eq!(read_json(&d.join("config.json"))["schedule"]["max_seconds"], 0.5);
}

/// Settings from a file, flags over it; --resume takes the run's settings again (its own
/// config.json included) but refuses other values and another dataset.
#[test]
fn config_file_data_path_and_resume_checks() {
    let d = scratch("resume-checks");
    dataset(&d.join("data"));
    dataset(&d.join("other"));
    std::fs::write(
        d.join("tiny.toml"),
        "model = \"seed\"\nsteps = 2\nbatch-rays = 64\nsamples = 8\nhidden = 16\nlayers = 2\nskip = 1\n",
    )
    .unwrap();
    let train = |args: &[&str]| command("train").current_dir(&d).args(args).output().unwrap();
    let first = ["--data", "data", "--out", "run", "--config", "tiny.toml", "--hidden", "24"];
    ok(&train(&first));
    let config = read_json(&d.join("run/config.json"));
    assert_eq!(config["data"]["path"], d.join("data").canonicalize().unwrap().to_str().unwrap());
    assert_eq!(config["model"]["model"], "seed", "the file picks the model");
    assert_eq!(config["model"]["net"]["hidden"], 24, "the flag overrides the file");
    assert_eq!(config["model"]["samples"], 8, "the file overrides the defaults");

    // The same command again with --resume, as a scheduler retries it.
    ok(&train(&[&first[..], &["--resume", "--steps", "3"]].concat()));
    assert_eq!(read_json(&d.join("run/summary.json"))["step"], 3);
    ok(&train(&["--resume", "--out", "run", "--config", "run/config.json", "--steps", "4"]));
    let out = train(&["--resume", "--out", "run", "--batch-rays", "128", "--hidden", "24"]);
    refused(&out, "--batch-rays 128 (the run's: 64)", "--resume keeps the run's settings");
    let out = train(&["--resume", "--out", "run", "--data", "other"]);
    refused(&out, "other", "is not the run's dataset");
    assert_eq!(read_json(&d.join("run/summary.json"))["step"], 4, "refusals leave the run");
    ok(&train(&["--resume", "--out", "run", "--data", "other", "--data-changed", "--steps", "5"]));
    // An ngp run's config.json starts a new run: its cube and image count are fitted anew.
    ok(&tiny(&d.join("ngp"), &[]));
    let again = d.join("ngp-again");
    let config = d.join("ngp/config.json");
    ok(&run(
        "train",
        &["--out", again.to_str().unwrap(), "--config", config.to_str().unwrap(), "--steps", "1"],
    ));
    assert_eq!(read_json(&again.join("config.json"))["model"], read_json(&config)["model"]);
}

#[test]
fn render_is_told_when_the_first_checkpoint_comes() {
    use wgnerf_cli::run_folder::{RunConfig, RunFolder, RunSchedule};
    let d = scratch("no-checkpoint");
    let run = RunFolder::create(&d).unwrap();
    let e = run.checkpoint_or_explain().unwrap_err().to_string();
    assert!(e.contains("neither a checkpoint"), "{e}");
    run.write_config(&RunConfig {
        data: wgnerf_cli::DataSource::new(None, None),
        model: wgnerf::models::ModelConfig::Seed(Default::default()),
        schedule: RunSchedule {
            steps: 300,
            eval_every: 100,
            save_every: 50,
            log_every: 25,
            max_seconds: None,
        },
        wgnerf_version: String::new(),
    })
    .unwrap();
    let e = run.checkpoint_or_explain().unwrap_err().to_string();
    assert!(e.contains("no checkpoint yet") && e.contains("first at step 50"), "{e}");
}

/// A tiny `transforms.json` dataset without a split: `n` 16x12 views from z = 4.
fn transforms(dir: &Path, n: usize) {
    std::fs::create_dir_all(dir.join("images")).unwrap();
    let frames: Vec<String> = (0..n)
        .map(|i| {
            image::RgbaImage::from_pixel(16, 12, image::Rgba([200, 100, 50, 255]))
                .save(dir.join(format!("images/{i:04}.png")))
                .unwrap();
            let x = 0.1 * i as f64;
            format!(
                r#"{{"file_path": "./images/{i:04}.png", "transform_matrix": [[1,0,0,{x}],[0,1,0,0],[0,0,1,4],[0,0,0,1]]}}"#
            )
        })
        .collect();
    let text = format!(r#"{{"camera_angle_x": 1.0, "frames": [{}]}}"#, frames.join(","));
    std::fs::write(dir.join("transforms.json"), text).unwrap();
}

/// `--holdout-every` chooses the val split of data that has none; config.json keeps it and
/// `--resume` keeps the run's.
#[test]
fn holdout_every_splits_data_without_a_split() {
    let d = scratch("holdout");
    let data = d.join("data");
    transforms(&data, 5);
    let data = data.to_str().unwrap();
    for (extra, kept, split) in [
        (&[][..], 8, "4 training views, 1 held-out"),
        (&["--holdout-every", "2"][..], 2, "2 training views, 3 held-out"),
        (&["--holdout-every", "0"][..], 0, "5 training views, 0 held-out"),
    ] {
        let out = d.join(format!("run-{kept}"));
        let err = ok(&tiny(&out, &[&["--data", data][..], extra].concat()));
        assert!(err.contains(split), "--holdout-every {kept}: {err}");
        assert_eq!(read_json(&out.join("config.json"))["data"]["holdout_every"], kept);
    }
    let out = d.join("run-2");
    // render's --data is split as the run split it: its three held-out views.
    let renders = d.join("renders");
    let r = renders.to_str().unwrap();
    ok(&run(
        "render",
        &["--checkpoint", out.to_str().unwrap(), "--data", data, "--split", "val", "--out", r],
    ));
    for name in ["0000", "0002", "0004"] {
        assert!(renders.join(format!("{name}.png")).is_file(), "held-out view {name} rendered");
    }
    assert!(!renders.join("0001.png").exists(), "a training view is not in val");
    let err = ok(&tiny(&out, &["--data", data, "--resume", "--steps", "3"]));
    assert!(err.contains("2 training views, 3 held-out"), "the run's split on resume: {err}");
    let refusal = tiny(&out, &["--data", data, "--resume", "--steps", "4", "--holdout-every", "3"]);
    refused(&refusal, "--holdout-every 3 (the run's: 2)", "--resume keeps the run's settings");
    let refusal = tiny(&d.join("bad"), &["--data", data, "--holdout-every", "-1"]);
    assert_eq!(refusal.status.code(), Some(2), "clap refuses a negative count");
    // Data with a split of its own would ignore the flag.
    let split = d.join("split");
    transforms(&split, 3);
    for name in ["train", "val"] {
        std::fs::copy(split.join("transforms.json"), split.join(format!("transforms_{name}.json"))).unwrap();
    }
    let refusal = tiny(&d.join("split-run"), &["--data", split.to_str().unwrap(), "--holdout-every", "2"]);
    refused(&refusal, "--holdout-every 2", "splits its views itself");
    let said = String::from_utf8_lossy(&refusal.stderr);
    assert!(!said.contains("images decoded"), "refused only after decoding:\n{said}");
    assert!(!d.join("split-run").exists(), "a failed start leaves no --out folder behind");
}

/// A config.json from before `--holdout-every` (and with model fields missing) still reads:
/// the loader's default split, the model's defaults.
#[test]
fn config_json_from_before_holdout_every_reads() {
    use wgnerf_cli::run_folder::RunConfig;
    let old = r#"{"data": {"path": "/data/scene", "format": "ngp"}, "model": {"model": "seed", "batch_rays": 512},
        "schedule": {"steps": 10, "eval_every": 5, "save_every": 5, "log_every": 1, "max_seconds": null},
        "wgnerf_version": "0.1.0"}"#;
    let rc: RunConfig = serde_json::from_str(old).unwrap();
    assert_eq!(rc.data.holdout_every, wgnerf::LoadOptions::default().holdout_every);
    let wgnerf::ModelConfig::Seed(c) = rc.model else { panic!("the seed model") };
    assert_eq!((c.batch_rays, c.samples), (512, wgnerf::TrainConfig::default().samples));
}

/// `--format` takes every layout the loaders read, and a forced layout the folder is not in
/// is an error naming it.
#[test]
fn format_flag_takes_every_layout() {
    let d = scratch("format");
    let data = d.join("data");
    transforms(&data, 3);
    let data = data.to_str().unwrap();
    let err = ok(&tiny(&d.join("ngp"), &["--data", data, "--format", "ngp"]));
    assert!(err.contains("training views"), "--format ngp: {err}");
    let refusal = tiny(&d.join("colmap"), &["--data", data, "--format", "colmap"]);
    let err = String::from_utf8_lossy(&refusal.stderr);
    assert_eq!(refusal.status.code(), Some(1), "not a COLMAP model, but clap takes the name:\n{err}");
    assert!(err.contains("error: ") && !err.contains("panicked"), "{err}");
    let refusal = tiny(&d.join("bad"), &["--data", data, "--format", "llff"]);
    assert_eq!(refusal.status.code(), Some(2), "clap refuses an unknown layout");
}

/// SIGTERM while the final evaluation renders (three 1600x1600 held-out views, seconds each
/// on a CPU rasterizer) ends the process within 5 s, with 128 + the signal; the checkpoint
/// written before the evaluation is kept.
#[test]
fn a_signal_during_the_final_evaluation_is_honoured_within_5_s() {
    use std::io::BufRead;
    let d = scratch("signal-final-eval");
    let data = d.join("data");
    std::fs::create_dir_all(data.join("pose")).unwrap();
    std::fs::create_dir_all(data.join("rgb")).unwrap();
    std::fs::write(data.join("intrinsics.txt"), "2000.0 800.0 800.0 0.\n0. 0. 0.\n0.\n1.\n1600 1600\n")
        .unwrap();
    for n in ["0_train_0000", "1_val_0000", "1_val_0001", "1_val_0002"] {
        std::fs::write(data.join("pose").join(format!("{n}.txt")), "1 0 0 0\n0 -1 0 0\n0 0 -1 4\n0 0 0 1\n")
            .unwrap();
        image::RgbaImage::from_pixel(1600, 1600, image::Rgba([200, 100, 50, 255]))
            .save(data.join("rgb").join(format!("{n}.png")))
            .unwrap();
    }
    let run_dir = d.join("run");
    let args = tiny_args(&run_dir, &["--data", data.to_str().unwrap(), "--eval-every", "0"]);
    let mut child = command("train").args(&args).stderr(std::process::Stdio::piped()).spawn().unwrap();
    let mut stderr = std::io::BufReader::new(child.stderr.take().unwrap());
    let mut line = String::new();
    while !line.starts_with("final evaluation") {
        line.clear();
        assert!(stderr.read_line(&mut line).unwrap() > 0, "train ended before its final evaluation");
    }
    let sent = std::time::Instant::now();
    assert!(Command::new("kill").args(["-TERM", &child.id().to_string()]).status().unwrap().success());
    let status = child.wait().unwrap();
    let took = sent.elapsed().as_secs_f64();
    assert_eq!(status.code(), Some(143), "exit status after SIGTERM");
    assert!(took < 5.0, "SIGTERM took {took:.1} s to end the final evaluation");
    assert!(run_dir.join("checkpoint.wgnerf").is_file(), "the checkpoint before the evaluation");
    // Within a view's tiles, not by the watchdog after its grace.
    let mut rest = String::new();
    std::io::Read::read_to_string(&mut stderr, &mut rest).unwrap();
    assert!(rest.contains("SIGTERM: stopped") && !rest.contains("not stopped"), "{rest}");
}

/// `render --split val` needs only the val split: a folder without training views renders.
#[test]
fn render_needs_only_the_split_it_renders() {
    let d = scratch("render-no-train");
    let data = d.join("data");
    dataset(&data);
    let run_dir = d.join("run");
    ok(&tiny(&run_dir, &["--data", data.to_str().unwrap()]));
    for n in ["0_train_0000", "0_train_0001"] {
        std::fs::remove_file(data.join(format!("pose/{n}.txt"))).unwrap();
        std::fs::remove_file(data.join(format!("rgb/{n}.png"))).unwrap();
    }
    let out = d.join("val");
    let args =
        ["--checkpoint", run_dir.to_str().unwrap(), "--data", data.to_str().unwrap(), "--split", "val"];
    ok(&run("render", &[&args[..], &["--out", out.to_str().unwrap()]].concat()));
    assert!(out.join("1_val_0000.png").is_file());
    // Training on it is refused, naming the folder.
    let out = tiny(&d.join("run2"), &["--data", data.to_str().unwrap()]);
    refused(&out, "data", "training split is empty");
}

/// `render --fit-appearance` on a tiny ngp run with embeddings: the fitted render and both
/// right-half scores, in the table and metrics.json; a model without embeddings is refused.
#[test]
fn render_fits_a_held_out_appearance() {
    let d = scratch("fit-appearance");
    let run_dir = d.join("run");
    #[rustfmt::skip]
    let train = [
        "--out", run_dir.to_str().unwrap(), "--appearance", "4", "--steps", "4",
        "--samples-per-step", "4096", "--hash-levels", "4", "--hash-table-log2", "12",
        "--hash-finest-res", "64", "--occupancy-res", "32", "--eval-every", "0", "--no-final-eval",
    ];
    ok(&run("train", &train));
    let out = d.join("val");
    let args = [
        "--checkpoint",
        run_dir.to_str().unwrap(),
        "--split",
        "val",
        "--limit",
        "1",
        "--out",
        out.to_str().unwrap(),
    ];
    let rendered = run("render", &[&args[..], &["--fit-appearance", "3"]].concat());
    ok(&rendered);
    let table = String::from_utf8_lossy(&rendered.stdout);
    assert!(table.contains("right halves"), "no right-half table:\n{table}");
    let metrics = read_json(&out.join("metrics.json"));
    let view = &metrics["views"][0];
    assert!(out.join(format!("{}_fitted.png", view["view"].as_str().unwrap())).is_file());
    for key in ["right_half_psnr_mean_embedding", "right_half_psnr_fitted_embedding"] {
        assert!(view[key].as_f64().is_some_and(f64::is_finite), "{key}: {:?}", view[key]);
        assert!(metrics[format!("mean_{key}")].as_f64().is_some(), "mean_{key}");
    }
    let seed = d.join("seed");
    ok(&tiny(&seed, &[]));
    let args = ["--checkpoint", seed.to_str().unwrap(), "--split", "val", "--out", out.to_str().unwrap()];
    let out = run("render", &[&args[..], &["--fit-appearance", "3"]].concat());
    refused(&out, "--fit-appearance", "no appearance embeddings");
}

/// Camera refinement: its learning rate in config.json, how far the cameras moved in the
/// summary, a held-out view's appearance fitted without the training images' corrections, and
/// training views rendered through them.
#[test]
fn camera_refinement_reports_the_moves_and_fits_appearance_without_them() {
    let d = scratch("camera-refinement");
    let run_dir = d.join("run");
    #[rustfmt::skip]
    let train = [
        "--out", run_dir.to_str().unwrap(), "--camera-lr", "1e-3", "--appearance", "4", "--steps", "4",
        "--samples-per-step", "4096", "--hash-levels", "4", "--hash-table-log2", "12",
        "--hash-finest-res", "64", "--occupancy-res", "32", "--eval-every", "0", "--no-final-eval",
    ];
    let err = ok(&run("train", &train));
    assert!(err.contains("camera refinement: the "), "no report of the moves:\n{err}");
    assert_eq!(read_json(&run_dir.join("config.json"))["model"]["camera_lr"].as_f64(), Some(1e-3));
    let moves = &read_json(&run_dir.join("summary.json"))["camera_corrections"];
    assert!(moves["cameras"].as_u64().is_some_and(|n| n > 10), "{moves}");
    // Four Adam steps of 1e-3 move each of a rotation's three components by at most about
    // 4e-3 rad: a turn of at most √3 · 4e-3 rad (0.40°).
    let degrees = moves["max_degrees"].as_f64().unwrap();
    assert!(degrees > 0.0 && degrees < 0.45, "{moves}");
    let out = d.join("val");
    #[rustfmt::skip]
    let render = [
        "--checkpoint", run_dir.to_str().unwrap(), "--split", "val", "--limit", "1",
        "--out", out.to_str().unwrap(), "--fit-appearance", "2",
    ];
    ok(&run("render", &render));
    let view = &read_json(&out.join("metrics.json"))["views"][0];
    assert!(view["right_half_psnr_fitted_embedding"].as_f64().is_some_and(f64::is_finite), "{view}");
    // Training views render through their corrected cameras.
    let train_out = d.join("train");
    #[rustfmt::skip]
    let render = [
        "--checkpoint", run_dir.to_str().unwrap(), "--split", "train", "--limit", "1",
        "--out", train_out.to_str().unwrap(),
    ];
    ok(&run("render", &render));
    let split = &read_json(&train_out.join("metrics.json"))["split"];
    assert_eq!(split.as_str(), Some("train (refined cameras)"), "{split}");
    // Without refinement, nothing is said of cameras.
    let plain = d.join("plain");
    let err = ok(&tiny(&plain, &[]));
    assert!(
        !err.contains("camera refinement")
            && read_json(&plain.join("summary.json"))["camera_corrections"].is_null()
    );
}

/// A tiny NSVF dataset of four 16x12 cameras on a ring of radius 0.5 looking out, and a
/// held-out one: a capture of a room from its middle.
fn outward_dataset(dir: &Path) {
    std::fs::create_dir_all(dir.join("pose")).unwrap();
    std::fs::create_dir_all(dir.join("rgb")).unwrap();
    std::fs::write(dir.join("intrinsics.txt"), "20.0 8.0 6.0 0.\n0. 0. 0.\n0.\n1.\n16 12\n").unwrap();
    for (i, n) in
        ["0_train_0000", "0_train_0001", "0_train_0002", "0_train_0003", "1_val_0000"].iter().enumerate()
    {
        let a = i as f64 * std::f64::consts::TAU / 5.0;
        let (c, s) = (a.cos(), a.sin());
        // OpenCV axes: x = (s, -c, 0), y (down) = (0, 0, -1), z (forward, outward) = (c, s, 0).
        let pose = format!("{s} 0 {c} {}\n{} 0 {s} {}\n0 -1 0 0\n0 0 0 1\n", 0.5 * c, -c, 0.5 * s);
        std::fs::write(dir.join("pose").join(format!("{n}.txt")), pose).unwrap();
        image::RgbaImage::from_pixel(16, 12, image::Rgba([200, 100, 50 + 40 * i as u8, 255]))
            .save(dir.join("rgb").join(format!("{n}.png")))
            .unwrap();
    }
}

/// Space is contracted by default where the training cameras do not look inward (said in a
/// warning), skipping faint samples; the flag decides where given; the built-in scene keeps
/// its box.
#[test]
fn cameras_looking_out_contract_space_by_default() {
    let d = scratch("contract-default");
    let data = d.join("data");
    outward_dataset(&data);
    #[rustfmt::skip]
    let small = [
        "--steps", "2", "--samples-per-step", "4096", "--hash-levels", "4", "--hash-table-log2", "12",
        "--hash-finest-res", "64", "--occupancy-res", "32", "--eval-every", "0", "--no-final-eval",
    ];
    let contract = |run: &Path| read_json(&run.join("config.json"))["model"]["contract"].as_bool();
    // Contracted space skips faint samples.
    let min_alpha =
        |run: &Path| read_json(&run.join("config.json"))["model"]["min_alpha"].as_f64().map(|a| a as f32);
    let capture = Some(wgnerf::models::ngp::CAPTURE_MIN_ALPHA);
    let train = |name: &str, extra: &[&str]| {
        let dir = d.join(name);
        let args = [&["--out", dir.to_str().unwrap()][..], &small, extra].concat();
        (ok(&run("train", &args)), dir)
    };
    let (err, out) = train("out", &["--data", data.to_str().unwrap()]);
    assert!(err.contains("do not all look inward"), "no warning:\n{err}");
    assert_eq!(contract(&out), Some(true));
    assert_eq!(min_alpha(&out), capture);
    let (err, boxed) = train("boxed", &["--data", data.to_str().unwrap(), "--contract", "false"]);
    assert!(!err.contains("look inward"), "{err}");
    assert_eq!(contract(&boxed), Some(false));
    assert_eq!(min_alpha(&boxed), Some(0.0));
    let (err, builtin) = train("builtin", &[]);
    assert!(!err.contains("look inward"), "{err}");
    assert_eq!(contract(&builtin), Some(false));
}

/// --config and run files that are FIFOs or devices are refused at once (a FIFO's open would
/// wait for a writer, /dev/zero never ends); a run's config.json holding a value that no
/// setting applies is refused, naming it.
#[test]
fn config_files_are_regular_and_applied() {
    let d = scratch("config-files");
    let fifo = d.join("settings.toml");
    assert!(Command::new("mkfifo").arg(&fifo).status().unwrap().success());
    refused(
        &tiny(&d.join("run"), &["--config", fifo.to_str().unwrap()]),
        "settings.toml",
        "not a regular file",
    );
    let zero = d.join("zero.toml");
    std::os::unix::fs::symlink("/dev/zero", &zero).unwrap();
    refused(&tiny(&d.join("run"), &["--config", zero.to_str().unwrap()]), "zero.toml", "not a regular file");
    let json = d.join("config.json");
    std::fs::write(&json, r#"{"model": {"model": "seed", "eps": 0.5}, "schedule": {}}"#).unwrap();
    refused(
        &tiny(&d.join("run"), &["--config", json.to_str().unwrap()]),
        "/model/eps = 0.5",
        "not a setting",
    );
    // A run folder whose config.json is a FIFO: render refuses it without opening it.
    let run_dir = d.join("fifo-run");
    std::fs::create_dir_all(&run_dir).unwrap();
    assert!(Command::new("mkfifo").arg(run_dir.join("config.json")).status().unwrap().success());
    let out =
        run("render", &["--checkpoint", run_dir.to_str().unwrap(), "--out", d.join("r").to_str().unwrap()]);
    refused(&out, "fifo-run", "config.json");
}

/// `train --help` states the defaults the library starts a run from (the default model's
/// first), under headings, with each model's own flags under its own.
#[test]
fn help_states_the_librarys_defaults() {
    for bin in ["train", "wgnerf"] {
        let args: &[&str] = if bin == "wgnerf" { &["train", "--help"] } else { &["--help"] };
        let out = run(bin, args);
        assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
        let help = String::from_utf8_lossy(&out.stdout).into_owned();
        let gpu = wgnerf::gpu::AdapterSummary { device_type: "DiscreteGpu".into(), ..Default::default() };
        let defaults = |model, builtin| wgnerf::trainer::defaults(model, builtin, &gpu).unwrap();
        let ((ngp, ngp_s), (seed, seed_s), (_, ngp_b)) =
            (defaults("ngp", false), defaults("seed", false), defaults("ngp", true));
        let (wgnerf::ModelConfig::Ngp(ngp), wgnerf::ModelConfig::Seed(seed)) = (ngp, seed) else {
            panic!("the models' defaults")
        };
        let line = |flag: &str| {
            help.lines()
                .skip_while(|l| !l.trim_start().starts_with(flag))
                .take(2)
                .collect::<Vec<_>>()
                .join(" ")
        };
        let steps = line("--steps");
        assert!(
            steps.contains(&format!("ngp: {} (built-in scene: {})", ngp_s.steps, ngp_b.steps)),
            "{steps}"
        );
        assert!(steps.contains(&format!("seed: {}", seed_s.steps)), "{steps}");
        let lr = line("--lr ");
        assert!(lr.contains(&format!("[ngp: {}; seed: {}]", ngp.lr, seed.lr)), "{lr}");
        assert!(line("--samples-per-step").contains(&ngp.samples_per_step.to_string()));
        for heading in ["Data:", "Output:", "Schedule:", "Both models:", "ngp model:", "seed model:"] {
            assert!(help.lines().any(|l| l == heading), "no heading {heading}:\n{help}");
        }
        // A seed-only flag sits under the seed's heading.
        let seed_part = &help[help.find("seed model:").unwrap()..];
        assert!(seed_part.contains("--batch-rays"), "{help}");
    }
}
