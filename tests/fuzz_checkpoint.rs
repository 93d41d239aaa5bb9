//! Thousands of random mutations of valid version 1 and 2 checkpoints, of both models (an
//! ngp one with its occupancy grid, appearance embeddings and pose corrections; byte flips,
//! truncations, insertions, header numbers swapped for NaN, huge or negative values, section
//! lengths that lie, the hash recomputed so that the damage reaches the parser) through
//! `Checkpoint::from_bytes` and `Checkpoint::load`: each is loaded or refused with a one-line
//! error, never a panic, within a time bound. Needs no GPU.

use std::panic::{catch_unwind, AssertUnwindSafe};
use std::path::Path;
use std::time::{Duration, Instant};

use wgnerf::models::seed::config::TrainConfig;
use wgnerf::models::seed::network::NetConfig;
use wgnerf::models::ModelConfig;
use wgnerf::rng::SplitMix64;
use wgnerf::Checkpoint;
use wgnerf_tests::{rng, scratch};

const MUTANTS: usize = 6000;

fn fnv1a(bytes: &[u8]) -> u64 {
    bytes.iter().fold(0xcbf2_9ce4_8422_2325u64, |h, &b| (h ^ b as u64).wrapping_mul(0x0000_0100_0000_01b3))
}

fn seed_checkpoint() -> Checkpoint {
    let config = wgnerf_tests::with!(
        TrainConfig::default(),
        net = wgnerf_tests::with!(
            NetConfig::default(),
            hidden = 8,
            layers = 2,
            skip = 1,
            pos_freqs = 1,
            dir_freqs = 1
        )
    );
    let mut state = config.initial_state().unwrap();
    state.step = 77;
    Checkpoint { model: ModelConfig::Seed(config), state, occupancy: None, seconds: None }
}

/// A tiny ngp model with every optional part: its occupancy grid with a measurement through
/// it, appearance embeddings and camera refinement's pose corrections, and its seconds of
/// training.
fn ngp_checkpoint() -> Checkpoint {
    let grid = wgnerf_tests::with!(
        wgnerf::kernels::hash_grid::HashGridConfig::default(),
        levels = 2,
        log2_table = 10,
        base_resolution = 4,
        finest_resolution = 16
    );
    let config = wgnerf_tests::with!(
        wgnerf::NgpConfig::default(),
        grid = grid,
        density_hidden = 8,
        colour_hidden = 8,
        occupancy_res = 16,
        appearance = 2,
        appearance_images = 3,
        camera_lr = 1e-4,
        cube = Some(wgnerf::estimator::SceneCube { lo: [-1.0; 3], size: 2.0 }),
    );
    let model = ModelConfig::Ngp(config);
    let cells = model.estimator_cells() as usize;
    let mut state = model.initial_state().unwrap();
    state.step = 33;
    let density = (0..cells).map(|c| (c % 7) as f32 * 0.5).collect();
    let bits = (0..cells / 32).map(|w| (w as u32).wrapping_mul(0x9e37_79b9)).collect();
    let measured = Some(wgnerf::state::RayBudget {
        rays_per_step: 448,
        per_ray: wgnerf::state::SamplesPerRay { marched: 31.5, kept: 11.25 },
    });
    let occupancy = Some(wgnerf::state::OccupancyState { density, bits, measured });
    Checkpoint { model, state, occupancy, seconds: Some(12.5) }
}

/// The file as the seed's first release wrote it.
fn version_1(ck: &Checkpoint) -> Vec<u8> {
    let ModelConfig::Seed(config) = &ck.model else { unreachable!("a seed checkpoint") };
    let header = serde_json::json!({
        "config": config,
        "step": ck.state.step,
        "n_params": ck.state.params.len(),
        "tensors": [],
        "optimizer": {"kind": "adam", "beta1": 0.9, "beta2": 0.999, "eps": 1e-8},
        "sections": ["params", "adam_m", "adam_v"],
    });
    let mut body = Vec::new();
    for section in [&ck.state.params, &ck.state.m, &ck.state.v] {
        section.iter().for_each(|v| body.extend_from_slice(&v.to_le_bytes()));
    }
    assemble(1, serde_json::to_string(&header).unwrap().as_bytes(), &body)
}

fn assemble(version: u32, header: &[u8], body: &[u8]) -> Vec<u8> {
    let mut b = b"WGNERFCK".to_vec();
    b.extend_from_slice(&version.to_le_bytes());
    b.extend_from_slice(&(header.len() as u32).to_le_bytes());
    b.extend_from_slice(header);
    b.extend_from_slice(body);
    let hash = fnv1a(&b);
    b.extend_from_slice(&hash.to_le_bytes());
    b
}

/// Version, header text and body (without the hash) of a valid file.
fn split(bytes: &[u8]) -> (u32, String, Vec<u8>) {
    let version = u32::from_le_bytes(bytes[8..12].try_into().unwrap());
    let hlen = u32::from_le_bytes(bytes[12..16].try_into().unwrap()) as usize;
    let header = String::from_utf8(bytes[16..16 + hlen].to_vec()).unwrap();
    (version, header, bytes[16 + hlen..bytes.len() - 8].to_vec())
}

fn pick(g: &mut SplitMix64, n: usize) -> usize {
    (g.next_u64() % n.max(1) as u64) as usize
}

const SWAPS: [&str; 10] =
    ["NaN", "1e400", "-1", "-0.0", "4294967296", "18446744073709551616", "0", "1e-400", "99999999999", "3.5"];

/// A number of the header replaced by a hostile one (or a `len`/`n_params` made to lie); the
/// header length and hash are rewritten so the parser, not the checksum, meets it.
fn swap_number(g: &mut SplitMix64, good: &[u8]) -> Vec<u8> {
    let (version, header, body) = split(good);
    let spans: Vec<(usize, usize)> = {
        let b = header.as_bytes();
        let mut out = Vec::new();
        let mut i = 0;
        while i < b.len() {
            if b[i].is_ascii_digit() || (b[i] == b'-' && b.get(i + 1).is_some_and(u8::is_ascii_digit)) {
                let start = i;
                i += 1;
                while i < b.len() && (b[i].is_ascii_digit() || b"+-.eE".contains(&b[i])) {
                    i += 1;
                }
                out.push((start, i));
            } else {
                i += 1;
            }
        }
        out
    };
    let (a, b) = spans[pick(g, spans.len())];
    let with = SWAPS[pick(g, SWAPS.len())];
    let mutated = format!("{}{with}{}", &header[..a], &header[b..]);
    assemble(version, mutated.as_bytes(), &body)
}

fn mutate(g: &mut SplitMix64, good: &[u8]) -> Vec<u8> {
    let mut b = good.to_vec();
    let rehash = |b: &mut Vec<u8>| {
        if b.len() >= 8 {
            let n = b.len() - 8;
            let hash = fnv1a(&b[..n]);
            b[n..].copy_from_slice(&hash.to_le_bytes());
        }
    };
    match pick(g, 6) {
        0 => {
            for _ in 0..1 + pick(g, 4) {
                let i = pick(g, b.len());
                b[i] ^= 1 << pick(g, 8);
            }
            if g.next_u64().is_multiple_of(2) {
                rehash(&mut b);
            }
        }
        1 => b.truncate(pick(g, b.len())),
        2 => {
            let at = pick(g, b.len());
            let extra: Vec<u8> = (0..1 + pick(g, 16)).map(|_| g.next_u64() as u8).collect();
            b.splice(at..at, extra);
            if g.next_u64().is_multiple_of(2) {
                rehash(&mut b);
            }
        }
        3 | 4 => b = swap_number(g, good),
        _ => {
            // The header length field lies.
            let lie = [0u32, 1, u32::MAX, 16 << 20, (16 << 20) + 1][pick(g, 5)];
            b[12..16].copy_from_slice(&lie.to_le_bytes());
        }
    }
    b
}

/// Loaded or refused with a one-line error naming the file; never a panic.
fn survives(what: &str, f: impl FnOnce() -> wgnerf::Result<Checkpoint>, file: &str, bytes: &[u8]) {
    match catch_unwind(AssertUnwindSafe(f)) {
        Ok(Ok(_)) => {}
        Ok(Err(e)) => {
            let e = e.to_string();
            assert!(!e.contains('\n'), "{what}: a multi-line error: {e}");
            assert!(e.contains(file), "{what}: error '{e}' does not name {file}");
        }
        Err(_) => {
            let dump = std::env::temp_dir().join("wgnerf-fuzz-panic.wgnerf");
            let _ = std::fs::write(&dump, bytes);
            panic!("{what} panicked on a mutant (written to {})", dump.display());
        }
    }
}

#[test]
fn mutated_checkpoints_never_panic() {
    let mut g = rng("fuzz_checkpoint");
    let dir = scratch!("fuzz-checkpoint");
    let (seed, ngp) = (seed_checkpoint(), ngp_checkpoint());
    let goods =
        [(seed.to_bytes().unwrap(), &seed), (version_1(&seed), &seed), (ngp.to_bytes().unwrap(), &ngp)];
    for (good, ck) in &goods {
        assert_eq!(
            &Checkpoint::from_bytes(good, Path::new("good.wgnerf")).unwrap(),
            *ck,
            "the unmutated file loads"
        );
    }
    let start = Instant::now();
    let mut slowest = Duration::ZERO;
    for i in 0..MUTANTS {
        let bytes = mutate(&mut g, &goods[i % goods.len()].0);
        let t0 = Instant::now();
        survives(
            "from_bytes",
            || Checkpoint::from_bytes(&bytes, Path::new("mutant.wgnerf")),
            "mutant.wgnerf",
            &bytes,
        );
        // Every eighth through a file too: load's own length checks before reading.
        if i % 8 == 0 {
            let path = dir.join(format!("m{}.wgnerf", i % 64));
            std::fs::write(&path, &bytes).unwrap();
            let name = path.file_name().unwrap().to_string_lossy().into_owned();
            survives("load", || Checkpoint::load(&path), &name, &bytes);
        }
        slowest = slowest.max(t0.elapsed());
    }
    let total = start.elapsed();
    eprintln!("{MUTANTS} mutants in {total:?}, slowest {slowest:?}");
    assert!(slowest < Duration::from_secs(1), "a mutant took {slowest:?}: a hang or a huge allocation");
    assert!(total < Duration::from_secs(20), "{total:?} for {MUTANTS} mutants");
}
