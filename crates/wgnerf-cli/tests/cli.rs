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
        &["--data", d.join("nowhere").to_str().unwrap(), "--out", d.join("run").to_str().unwrap()],
    );
    refused(&out, "nowhere", "no such file");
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
    refused(&out, "config.json", "No such file");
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
    let out = run("train", &["--hidden", "12", "--out", d.to_str().unwrap()]);
    refused(&out, "--hidden 12", "multiple of 8");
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
    let small = ["--hidden", "16", "--layers", "2", "--skip", "1", "--batch-rays", "64", "--samples", "8"];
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

    // --overwrite starts a new run there, without the old run's files.
    let mut args = vec!["--out", r, "--overwrite", "--steps", "2", "--eval-every", "2"];
    args.extend_from_slice(&small);
    let out = run("train", &args);
    assert!(out.status.success(), "overwrite failed:\n{}", String::from_utf8_lossy(&out.stderr));
    assert_eq!(read_json(&run_dir.join("summary.json"))["step"], 2);
    assert!(!run_dir.join("eval_000004.png").exists(), "the old run's pictures are gone");
}
