//! Checkpoints round-trip, and truncated, empty, foreign or corrupted files are refused with
//! an error naming the file. Needs no GPU.

use wgnerf::models::seed::config::TrainConfig;
use wgnerf::models::seed::network::NetConfig;
use wgnerf::models::ModelConfig;
use wgnerf::Checkpoint;
use wgnerf_tests::scratch;

fn sample() -> Checkpoint {
    let config = wgnerf_tests::with!(
        TrainConfig::default(),
        net = wgnerf_tests::with!(
            NetConfig::default(),
            hidden = 16,
            layers = 2,
            skip = 1,
            pos_freqs = 2,
            dir_freqs = 1
        )
    );
    let mut state = config.initial_state().unwrap();
    state.step = 1234;
    state.m.iter_mut().enumerate().for_each(|(i, m)| *m = i as f32 * 1e-3);
    state.v.iter_mut().enumerate().for_each(|(i, v)| *v = i as f32 * 1e-6);
    Checkpoint { model: ModelConfig::Seed(config), state, occupancy: None, seconds: None }
}

#[test]
fn round_trip_through_a_file() {
    let dir = scratch!("ckpt-ok");
    let path = dir.join("run.wgnerf");
    let ck = sample();
    ck.save(&path).unwrap();
    assert!(!dir.join("run.wgnerf.tmp").exists(), "the temporary file is renamed away");
    assert_eq!(Checkpoint::load(&path).unwrap(), ck);
    // A run folder resolves to the checkpoint inside it.
    ck.save(&dir.join(wgnerf::checkpoint::FILE_NAME)).unwrap();
    assert_eq!(Checkpoint::load(&dir).unwrap(), ck);
}

fn refused(bytes: &[u8], problem: &str) {
    // A folder per call: tests run in parallel and each empties its scratch folder.
    static CALLS: std::sync::atomic::AtomicUsize = std::sync::atomic::AtomicUsize::new(0);
    let n = CALLS.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
    let dir = scratch!(&format!("ckpt-bad-{n}"));
    let path = dir.join("broken.wgnerf");
    std::fs::write(&path, bytes).unwrap();
    let e = Checkpoint::load(&path).expect_err("must be refused").to_string();
    assert!(e.contains("broken.wgnerf"), "error '{e}' does not name the file");
    assert!(e.contains(problem), "error '{e}' does not say '{problem}'");
}

#[test]
fn bad_checkpoints_are_refused() {
    let good = sample().to_bytes().unwrap();
    refused(&[], "empty file");
    refused(b"\x89PNG\r\n\x1a\n0000000000000000", "not a wgnerf checkpoint");
    refused(&good[..good.len() / 2], "truncated");
    refused(&good[..20], "truncated");
    let mut flipped = good.clone();
    let mid = flipped.len() / 2;
    flipped[mid] ^= 0x40;
    refused(&flipped, "checksum mismatch");
    let mut version = good.clone();
    version[8] = 99;
    refused(&version, "version 99");
}

#[test]
fn missing_checkpoint_names_the_path() {
    let dir = scratch!("ckpt-missing");
    let e = Checkpoint::load(&dir.join("none.wgnerf")).expect_err("missing").to_string();
    assert!(e.contains("none.wgnerf"), "{e}");
}

fn fnv1a(bytes: &[u8]) -> u64 {
    bytes.iter().fold(0xcbf2_9ce4_8422_2325u64, |h, &b| (h ^ b as u64).wrapping_mul(0x0000_0100_0000_01b3))
}

/// A version 1 file (as the seed's first release wrote it) still loads, as a seed model.
#[test]
fn version_1_checkpoints_still_load() {
    let ck = sample();
    let config = match &ck.model {
        ModelConfig::Seed(c) => c.clone(),
        #[allow(unreachable_patterns)]
        _ => unreachable!("sample is a seed model"),
    };
    let header = serde_json::json!({
        "config": config,
        "step": ck.state.step,
        "n_params": ck.state.params.len(),
        "tensors": [],
        "optimizer": {"kind": "adam", "beta1": 0.9, "beta2": 0.999, "eps": 1e-8},
        "sections": ["params", "adam_m", "adam_v"],
    });
    let json = serde_json::to_vec(&header).unwrap();
    let mut bytes = b"WGNERFCK".to_vec();
    bytes.extend_from_slice(&1u32.to_le_bytes());
    bytes.extend_from_slice(&(json.len() as u32).to_le_bytes());
    bytes.extend_from_slice(&json);
    for section in [&ck.state.params, &ck.state.m, &ck.state.v] {
        section.iter().for_each(|v| bytes.extend_from_slice(&v.to_le_bytes()));
    }
    let hash = fnv1a(&bytes);
    bytes.extend_from_slice(&hash.to_le_bytes());
    let dir = scratch!("ckpt-v1");
    let path = dir.join("v1.wgnerf");
    std::fs::write(&path, &bytes).unwrap();
    assert_eq!(Checkpoint::load(&path).unwrap(), ck);
}

/// Header fields are held to the rules of the flags, and the file to the length its header
/// implies, before the rest is read; non-finite values and non-regular files are refused.
#[test]
fn hostile_checkpoints_are_refused_early() {
    let good = sample().to_bytes().unwrap();
    let hlen = u32::from_le_bytes(good[12..16].try_into().unwrap()) as usize;
    let header: serde_json::Value = serde_json::from_slice(&good[16..16 + hlen]).unwrap();
    let with_header = |h: &serde_json::Value| {
        let json = serde_json::to_vec(h).unwrap();
        let mut b = good[..12].to_vec();
        b.extend_from_slice(&(json.len() as u32).to_le_bytes());
        b.extend_from_slice(&json);
        b.extend_from_slice(&good[16 + hlen..good.len() - 8]);
        let hash = fnv1a(&b);
        b.extend_from_slice(&hash.to_le_bytes());
        b
    };
    let mut h = header.clone();
    h["model"]["samples"] = 4096.into();
    refused(&with_header(&h), "samples 4096");
    let mut h = header.clone();
    h["model"]["beta2"] = 1.5.into();
    refused(&with_header(&h), "betas");
    let mut h = header.clone();
    h["n_params"] = 7.into();
    refused(&with_header(&h), "parameters");
    let mut h = header.clone();
    h["seconds"] = (-5.0).into();
    refused(&with_header(&h), "-5 seconds of training: not a time");
    // A NaN parameter (with a matching checksum) is a diverged run.
    let mut nan = good.clone();
    let at = 16 + hlen;
    nan[at..at + 4].copy_from_slice(&f32::NAN.to_le_bytes());
    let n = nan.len();
    let hash = fnv1a(&nan[..n - 8]);
    nan[n - 8..].copy_from_slice(&hash.to_le_bytes());
    refused(&nan, "NaN");
    // The state's own NaN is never written.
    let mut ck = sample();
    ck.state.params[3] = f32::INFINITY;
    assert!(ck.to_bytes().unwrap_err().to_string().contains("NaN or infinite"));

    let dir = scratch!("ckpt-hostile");
    // A huge sparse file with a valid start is refused by its length, not read.
    let sparse = dir.join("sparse.wgnerf");
    let f = std::fs::File::create(&sparse).unwrap();
    f.set_len(4 << 30).unwrap();
    drop(f);
    std::fs::OpenOptions::new()
        .write(true)
        .open(&sparse)
        .and_then(|mut f| std::io::Write::write_all(&mut f, &good[..16 + hlen]))
        .unwrap();
    let t0 = std::time::Instant::now();
    let e = Checkpoint::load(&sparse).unwrap_err().to_string();
    assert!(e.contains("the header implies"), "{e}");
    assert!(t0.elapsed().as_secs_f64() < 5.0, "the 4 GiB file was read");
    // A folder named as a checkpoint file, and a FIFO.
    assert!(Checkpoint::load(&dir.join(".")).unwrap_err().to_string().contains("checkpoint.wgnerf"));
    let fifo = dir.join("fifo.wgnerf");
    let made = std::process::Command::new("mkfifo").arg(&fifo).status().map(|s| s.success()).unwrap_or(false);
    assert!(made, "mkfifo {}", fifo.display());
    let e = Checkpoint::load(&fifo).unwrap_err().to_string();
    assert!(e.contains("not a regular file"), "{e}");
}
