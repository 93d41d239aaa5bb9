//! Every dataset parser against thousands of mutated copies of valid files (byte flips,
//! truncations, insertions, numbers swapped for NaN, huge or negative values): each load
//! must return Ok or an error, never panic (caught and reported with the seed to replay),
//! never take long, and the process must stay small. Needs no GPU.

use std::panic::{catch_unwind, AssertUnwindSafe};
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use wgnerf::dataset::{load, Format};
use wgnerf::rng::SplitMix64;
use wgnerf_tests::scratch;

#[path = "dataset_fixtures.rs"]
mod fixtures;

/// Cases per parser; the whole test stays within a few seconds on 2 cores.
const CASES: usize = 600;

const SWAPS: [&str; 16] = [
    "nan",
    "NaN",
    "inf",
    "-inf",
    "1e308",
    "1e999",
    "-1",
    "0",
    "-0",
    "1e-50",
    "1e50",
    "18446744073709551616",
    "4294967295",
    "99999999",
    "\"x\"",
    "[]",
];

fn pick(rng: &mut SplitMix64, n: usize) -> usize {
    (rng.next_u64() % n.max(1) as u64) as usize
}

/// One to three random mutations of `orig`; `binary` files get number swaps as raw words.
fn mutate(rng: &mut SplitMix64, orig: &[u8], binary: bool) -> Vec<u8> {
    let mut b = orig.to_vec();
    for _ in 0..1 + pick(rng, 3) {
        match pick(rng, 4) {
            0 if !b.is_empty() => {
                let i = pick(rng, b.len());
                b[i] ^= 1 << pick(rng, 8);
            }
            1 => b.truncate(pick(rng, b.len() + 1)),
            2 => {
                let i = pick(rng, b.len() + 1);
                let n = 1 + pick(rng, 8);
                let ins: Vec<u8> = (0..n).map(|_| rng.next_u64() as u8).collect();
                b.splice(i..i, ins);
            }
            _ if binary && b.len() >= 8 => {
                let i = pick(rng, b.len() - 7);
                let words: [[u8; 8]; 6] = [
                    f64::NAN.to_le_bytes(),
                    f64::INFINITY.to_le_bytes(),
                    (-1e300f64).to_le_bytes(),
                    u64::MAX.to_le_bytes(),
                    (1u64 << 40).to_le_bytes(),
                    0u64.to_le_bytes(),
                ];
                b[i..i + 8].copy_from_slice(&words[pick(rng, words.len())]);
            }
            _ => {
                // A number token (digits, sign, dot, exponent) swapped for a hostile value.
                let starts: Vec<usize> = (0..b.len())
                    .filter(|&i| b[i].is_ascii_digit() && (i == 0 || !b[i - 1].is_ascii_digit()))
                    .collect();
                if starts.is_empty() {
                    continue;
                }
                let s = starts[pick(rng, starts.len())];
                let mut e = s;
                while e < b.len() && (b[e].is_ascii_digit() || b"+-.eE".contains(&b[e])) {
                    e += 1;
                }
                b.splice(s..e, SWAPS[pick(rng, SWAPS.len())].bytes());
            }
        }
    }
    b
}

/// The peak resident memory of this process in KiB (Linux), to check it stays bounded.
fn peak_rss_kib() -> Option<u64> {
    let status = std::fs::read_to_string("/proc/self/status").ok()?;
    let line = status.lines().find(|l| l.starts_with("VmHWM:"))?;
    line.split_whitespace().nth(1)?.parse().ok()
}

struct Target {
    what: &'static str,
    root: PathBuf,
    format: Format,
    files: Vec<(PathBuf, Vec<u8>)>,
    binary: bool,
}

fn target(what: &'static str, root: &Path, format: Format, files: &[&str], binary: bool) -> Target {
    let files = files.iter().map(|f| (root.join(f), std::fs::read(root.join(f)).unwrap())).collect();
    Target { what, root: root.to_path_buf(), format, files, binary }
}

#[test]
fn mutated_files_never_panic_hang_or_blow_up() {
    let mut rng = wgnerf_tests::rng("fuzz_loaders");
    let cams = fixtures::cameras(4);
    let d = scratch!("fuzz-nsvf");
    fixtures::nsvf(&d, &cams);
    let nsvf = target("NSVF", &d, Format::Nsvf, &["intrinsics.txt", "pose/0_0001.txt", "bbox.txt"], false);
    let d = scratch!("fuzz-blender");
    fixtures::blender(&d, &cams);
    let blender = target("Blender", &d, Format::Blender, &["transforms_train.json"], false);
    let d = scratch!("fuzz-ngp");
    fixtures::ngp(&d, &cams, r#", "scale": 0.5, "offset": [0.5, 0.5, 0.5]"#);
    let ngp = target("instant-ngp", &d, Format::Ngp, &["transforms.json"], false);
    let model = ["sparse/0/cameras", "sparse/0/images", "sparse/0/points3D"];
    let d = fixtures::colmap_at(&scratch!("fuzz-colmap-txt"), &cams, false);
    let txt: Vec<String> = model.iter().map(|f| format!("{f}.txt")).collect();
    let colmap_txt =
        target("COLMAP text", &d, Format::Colmap, &txt.iter().map(String::as_str).collect::<Vec<_>>(), false);
    let d = fixtures::colmap_at(&scratch!("fuzz-colmap-bin"), &cams, true);
    let bin: Vec<String> = model.iter().map(|f| format!("{f}.bin")).collect();
    let colmap_bin = target(
        "COLMAP binary",
        &d,
        Format::Colmap,
        &bin.iter().map(String::as_str).collect::<Vec<_>>(),
        true,
    );

    // Panics are caught and counted, not printed case by case.
    std::panic::set_hook(Box::new(|_| {}));
    let start = Instant::now();
    let mut report = Vec::new();
    let mut panics = Vec::new();
    let mut multiline = Vec::new();
    let mut slowest = Duration::ZERO;
    for t in [nsvf, blender, ngp, colmap_txt, colmap_bin] {
        assert!(load(&t.root, Some(t.format)).is_ok(), "{}: the unmutated dataset loads", t.what);
        let (mut ok, mut refused) = (0, 0);
        let began_target = Instant::now();
        for case in 0..CASES {
            let (path, orig) = &t.files[pick(&mut rng, t.files.len())];
            let bytes = mutate(&mut rng, orig, t.binary);
            std::fs::write(path, &bytes).unwrap();
            let began = Instant::now();
            match catch_unwind(AssertUnwindSafe(|| load(&t.root, Some(t.format)))) {
                Ok(Ok(_)) => ok += 1,
                Ok(Err(e)) => {
                    refused += 1;
                    let msg = e.to_string();
                    if msg.contains('\n') {
                        multiline.push(format!("{}: {msg}", t.what));
                    }
                }
                Err(_) => panics.push(format!(
                    "{} case {case}: {} mutated to {:?}",
                    t.what,
                    path.display(),
                    String::from_utf8_lossy(&bytes)
                )),
            }
            slowest = slowest.max(began.elapsed());
            std::fs::write(path, orig).unwrap();
        }
        report.push(format!(
            "{}: {ok} loaded, {refused} refused ({:.1} s)",
            t.what,
            began_target.elapsed().as_secs_f64()
        ));
    }
    let _ = std::panic::take_hook();
    let secs = start.elapsed().as_secs_f64();
    eprintln!("fuzz: {} cases in {secs:.1} s, slowest {slowest:.2?}; {}", 5 * CASES, report.join("; "));
    assert!(panics.is_empty(), "{} panics, first: {}", panics.len(), panics[0]);
    assert!(multiline.is_empty(), "{} errors span lines, first: {}", multiline.len(), multiline[0]);
    assert!(slowest < Duration::from_secs(2), "one load took {slowest:?}");
    if let Some(kib) = peak_rss_kib() {
        eprintln!("fuzz: peak resident memory {} MiB", kib / 1024);
        assert!(kib < 1 << 20, "peak resident memory {} MiB", kib / 1024);
    }
}

/// `mutate`d copies of `orig` written to `path`, each handed to `parse`: Ok or a one-line
/// error, never a panic or a slow parse. Returns (loaded, refused).
fn fuzz_file<T, E: std::fmt::Display>(
    rng: &mut SplitMix64,
    what: &str,
    path: &Path,
    orig: &[u8],
    parse: impl Fn(&Path) -> Result<T, E>,
) -> (usize, usize) {
    std::panic::set_hook(Box::new(|_| {}));
    let (mut ok, mut refused) = (0, 0);
    let mut failures = Vec::new();
    for case in 0..CASES {
        let bytes = mutate(rng, orig, false);
        std::fs::write(path, &bytes).unwrap();
        let began = Instant::now();
        match catch_unwind(AssertUnwindSafe(|| parse(path))) {
            Ok(Ok(_)) => ok += 1,
            Ok(Err(e)) if e.to_string().contains('\n') => {
                failures.push(format!("case {case}: multi-line: {e}"))
            }
            Ok(Err(_)) => refused += 1,
            Err(_) => failures.push(format!("case {case}: panic on {:?}", String::from_utf8_lossy(&bytes))),
        }
        if began.elapsed() > Duration::from_secs(2) {
            failures.push(format!("case {case}: took {:?}", began.elapsed()));
        }
    }
    let _ = std::panic::take_hook();
    assert!(failures.is_empty(), "{what}: {} failures, first: {}", failures.len(), failures[0]);
    eprintln!("fuzz {what}: {ok} loaded, {refused} refused");
    (ok, refused)
}

/// The parsers added after the dataset loaders: nerfstudio camera paths and `train --config`
/// files (TOML and JSON, a run's config.json among them).
#[test]
fn mutated_camera_paths_and_config_files_never_panic() {
    let mut rng = wgnerf_tests::rng("fuzz_parsers");
    let d = scratch!("fuzz-parsers");
    let path = d.join("path.json");
    let text = r#"{"render_width": 8, "render_height": 6, "camera_type": "perspective", "camera_path": [
        {"camera_to_world": [1,0,0,0, 0,1,0,0, 0,0,1,4, 0,0,0,1], "fov": 50, "aspect": 1.33},
        {"camera_to_world": [0,-1,0,0, 1,0,0,0, 0,0,1,3, 0,0,0,1], "fov": 40, "aspect": 1.33}]}"#;
    let (ok, refused) =
        fuzz_file(&mut rng, "camera path", &path, text.as_bytes(), wgnerf::camera_path::read_camera_path);
    assert!(ok > 0 && refused > 0, "mutations that all load or all fail test nothing");
    let toml = d.join("settings.toml");
    let text = "steps = 300\nmax-seconds = 60.5\nlr = 1e-2\nmodel = \"ngp\"\nhash-table-log2 = 17\n";
    fuzz_file(&mut rng, "TOML config", &toml, text.as_bytes(), wgnerf_cli::train::Settings::read);
    let json = d.join("config.json");
    let text = r#"{"data": {"path": null, "format": null, "holdout_every": 8},
        "model": {"model": "seed", "batch_rays": 1024, "samples": 24, "lr": 0.004, "near": 2.0, "far": 6.0},
        "schedule": {"steps": 300, "eval_every": 100, "save_every": 100, "log_every": 25, "max_seconds": null}}"#;
    fuzz_file(&mut rng, "run config.json", &json, text.as_bytes(), wgnerf_cli::train::Settings::read);
}
