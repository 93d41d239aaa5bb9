//! `train` killed with SIGKILL at random moments (mid-step, mid-checkpoint) and resumed each
//! time with the same command plus --resume (the dead process's lock taken over) ends with the
//! same parameters as an uninterrupted run: the seed model is deterministic, so bit for bit.

use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::{Duration, Instant, SystemTime, UNIX_EPOCH};

use wgnerf::checkpoint::FILE_NAME;
use wgnerf::Checkpoint;

fn scratch(name: &str) -> PathBuf {
    let dir = Path::new(env!("CARGO_TARGET_TMPDIR")).join(format!("kill9-{name}"));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

/// Two 16x12 training views and one held-out view, as cli.rs writes them.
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

fn train(data: &Path, out: &Path, resume: bool) -> Command {
    let mut c = Command::new(env!("CARGO_BIN_EXE_train"));
    c.args(["--data", data.to_str().unwrap(), "--out", out.to_str().unwrap()]);
    c.args(["--model", "seed", "--batch-rays", "64", "--samples", "8", "--hidden", "16", "--layers", "2"]);
    c.args(["--skip", "1", "--save-every", "1", "--eval-every", "0", "--steps", "12", "--no-final-eval"]);
    if resume {
        c.arg("--resume");
    }
    c.stdout(std::process::Stdio::null()).stderr(std::process::Stdio::piped());
    c
}

fn finished(out: &std::process::Output) {
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "train failed:\n{err}");
    assert!(!err.contains("panicked"), "{err}");
}

fn final_params(run: &Path) -> (u32, Vec<f32>) {
    let ck = Checkpoint::load(&run.join(FILE_NAME)).unwrap();
    (ck.state.step, ck.state.params)
}

#[test]
fn killed_runs_resume_to_the_uninterrupted_parameters() {
    let d = scratch("run");
    let data = d.join("data");
    dataset(&data);
    let t0 = Instant::now();
    let whole = d.join("whole");
    finished(&train(&data, &whole, false).output().unwrap());
    let clean_run = t0.elapsed();
    let expected = final_params(&whole);
    assert_eq!(expected.0, 12);

    // Clock-seeded kill times (printed: WGNERF_TEST_SEED replays them).
    let seed = std::env::var("WGNERF_TEST_SEED")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or_else(|| SystemTime::now().duration_since(UNIX_EPOCH).unwrap().as_nanos() as u64);
    eprintln!("kill9: WGNERF_TEST_SEED={seed}");
    let mut g = wgnerf::rng::SplitMix64::new(seed);
    let killed = d.join("killed");
    let kills = 3 + (g.next_u64() % 3) as usize;
    let mut done_kills = 0;
    for attempt in 0..kills + 20 {
        // Resume once a checkpoint exists; before it the first run starts over.
        let resume = killed.join(FILE_NAME).exists();
        if !resume {
            let _ = std::fs::remove_dir_all(&killed);
        }
        let mut child = train(&data, &killed, resume).spawn().unwrap();
        if done_kills == kills {
            finished(&child.wait_with_output().unwrap());
            break;
        }
        // A random moment within a clean run's length (its start-up included).
        let wait = clean_run.mul_f64(g.next_f64());
        let until = Instant::now() + wait;
        while Instant::now() < until && child.try_wait().unwrap().is_none() {
            std::thread::sleep(Duration::from_millis(2));
        }
        if child.try_wait().unwrap().is_none() {
            child.kill().unwrap(); // SIGKILL on unix
            done_kills += 1;
            eprintln!("attempt {attempt}: killed after {wait:?}");
        }
        let out = child.wait_with_output().unwrap();
        assert!(!String::from_utf8_lossy(&out.stderr).contains("panicked"));
        if out.status.success() && final_params(&killed).0 == 12 {
            // Finished before the kill: the remaining kills go to a fresh run.
            std::fs::remove_dir_all(&killed).unwrap();
        }
    }
    assert_eq!(done_kills, kills, "every kill landed");
    let got = final_params(&killed);
    assert_eq!(got.0, 12);
    let differ = got.1.iter().zip(&expected.1).filter(|(a, b)| a.to_bits() != b.to_bits()).count();
    assert_eq!(differ, 0, "{differ} of {} parameters differ from the uninterrupted run", got.1.len());
}
