//! Checkpoints round-trip, and truncated, empty, foreign or corrupted files are refused with
//! an error naming the file. Needs no GPU.

use wgnerf::checkpoint::Checkpoint;
use wgnerf::config::TrainConfig;
use wgnerf::network::NetConfig;
use wgnerf::trainer::TrainState;
use wgnerf_tests::scratch;

fn sample() -> Checkpoint {
    let config = TrainConfig {
        net: NetConfig { hidden: 16, layers: 2, skip: 1, pos_freqs: 2, dir_freqs: 1 },
        ..TrainConfig::default()
    };
    let mut state = TrainState::initial(&config).unwrap();
    state.step = 1234;
    state.m.iter_mut().enumerate().for_each(|(i, m)| *m = i as f32 * 1e-3);
    state.v.iter_mut().enumerate().for_each(|(i, v)| *v = i as f32 * 1e-6);
    Checkpoint { config, state }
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
    let dir = scratch!("ckpt-bad");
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
