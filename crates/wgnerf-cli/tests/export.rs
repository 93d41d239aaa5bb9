//! `export mesh` as a user runs it, on a tiny ngp run of the built-in scene: a binary PLY whose
//! vertices lie in the scene cube, one-line errors for bad input; and `Model::densities` of the
//! trained model through the library.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};
use std::sync::Arc;

fn scratch(name: &str) -> PathBuf {
    let dir = Path::new(env!("CARGO_TARGET_TMPDIR")).join(format!("export-{name}"));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

/// `train ARGS`, or `wgnerf export ARGS` (the umbrella binary's subcommand).
fn run(bin: &str, args: &[&str]) -> Output {
    let mut command = match bin {
        "train" => Command::new(env!("CARGO_BIN_EXE_train")),
        _ => {
            let mut c = Command::new(env!("CARGO_BIN_EXE_wgnerf"));
            c.arg(bin);
            c
        }
    };
    command.args(args).output().expect("binary runs")
}

fn ok(out: &Output) -> String {
    let err = String::from_utf8_lossy(&out.stderr).into_owned();
    assert!(out.status.success(), "failed:\n{err}");
    err + &String::from_utf8_lossy(&out.stdout)
}

/// Exits with 1, one `error:` line naming `what` and saying `problem`, no panic.
fn refused(out: &Output, what: &str, problem: &str) {
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(1), "exit code, stderr:\n{err}");
    assert!(!err.contains("panicked"), "panicked:\n{err}");
    let lines: Vec<&str> = err.lines().filter(|l| l.starts_with("error: ")).collect();
    assert_eq!(lines.len(), 1, "one error line in:\n{err}");
    assert!(lines[0].contains(what), "'{}' does not name '{what}'", lines[0]);
    assert!(lines[0].contains(problem), "'{}' does not say '{problem}'", lines[0]);
}

/// The PLY's vertices (position, colour) and triangles, checking the header and the sizes.
type Ply = (Vec<[f32; 3]>, Vec<[u32; 3]>);

fn read_ply(path: &Path) -> Ply {
    let bytes = std::fs::read(path).unwrap();
    let end = b"end_header\n";
    let at = bytes.windows(end.len()).position(|w| w == end).expect("end_header") + end.len();
    let header = std::str::from_utf8(&bytes[..at]).unwrap();
    assert!(header.starts_with("ply\nformat binary_little_endian 1.0\n"), "{header}");
    for p in ["property float x", "property uchar red", "property uchar blue", "property list uchar int"] {
        assert!(header.contains(p), "no '{p}' in {header}");
    }
    let count = |element: &str| -> usize {
        let line = header.lines().find(|l| l.starts_with(element)).unwrap();
        line.rsplit(' ').next().unwrap().parse().unwrap()
    };
    let (nv, nf) = (count("element vertex"), count("element face"));
    let body = &bytes[at..];
    assert_eq!(body.len(), nv * 15 + nf * 13, "body size for {nv} vertices and {nf} faces");
    let f32_at = |o: usize| f32::from_le_bytes(body[o..o + 4].try_into().unwrap());
    let vertices = (0..nv).map(|i| std::array::from_fn(|a| f32_at(i * 15 + a * 4))).collect();
    let faces = (0..nf)
        .map(|i| {
            let o = nv * 15 + i * 13;
            assert_eq!(body[o], 3, "face {i} is not a triangle");
            std::array::from_fn(|k| {
                let s = o + 1 + k * 4;
                i32::from_le_bytes(body[s..s + 4].try_into().unwrap()) as u32
            })
        })
        .collect();
    (vertices, faces)
}

#[test]
fn export_mesh_of_a_tiny_ngp_run() {
    let d = scratch("ngp");
    let run_dir = d.join("run");
    let r = run_dir.to_str().unwrap();
    #[rustfmt::skip]
    let train = [
        "--out", r, "--steps", "80", "--samples-per-step", "4096", "--hash-levels", "4",
        "--hash-table-log2", "12", "--hash-finest-res", "64", "--occupancy-res", "32",
        "--eval-every", "0", "--no-final-eval",
    ];
    ok(&run("train", &train));

    // The library: densities on a grid over the cube are finite and non-negative.
    let ctx = Arc::new(wgnerf::gpu::GpuContext::new(None).unwrap());
    let mut model = wgnerf::model::Model::load(ctx, &run_dir, Default::default()).unwrap();
    let cube = model.scene_cube().expect("an ngp model has a scene cube");
    let g = 8;
    let points: Vec<[f32; 3]> =
        (0..g * g * g).map(|i| [i % g, i / g % g, i / (g * g)].map(|c| c as f32 / (g - 1) as f32)).collect();
    let sigma = model.densities(&points).unwrap();
    assert_eq!(sigma.len(), points.len());
    assert!(sigma.iter().all(|s| s.is_finite() && *s >= 0.0), "{sigma:?}");
    let rgb = model.colours(&points[..4]).unwrap();
    assert!(rgb.iter().flatten().all(|c| (0.0..=1.0).contains(c)), "{rgb:?}");
    // The built-in scene's large sphere (centre (0.25, 0.2, 0.05), radius 0.55) against empty
    // space above every solid (z = 0.85), both seen by the upper-hemisphere cameras.
    let unit = |w: [f32; 3]| std::array::from_fn::<f32, 3, _>(|a| (w[a] - cube.lo[a]) / cube.size);
    let shell: Vec<[f32; 3]> = (0..64)
        .map(|i| {
            let (theta, phi) = (i as f32 * 2.4, (i as f32 + 0.5) / 64.0 * 2.0 - 1.0);
            let (r, z) = ((1.0 - phi * phi).sqrt(), phi);
            unit([0.25 + 0.55 * r * theta.cos(), 0.2 + 0.55 * r * theta.sin(), 0.05 + 0.55 * z])
        })
        .collect();
    let empty: Vec<[f32; 3]> =
        (0..64).map(|i| unit([(i % 8) as f32 * 0.2 - 0.7, (i / 8) as f32 * 0.2 - 0.7, 0.85])).collect();
    let mean = |p: &[[f32; 3]]| model.densities(p).unwrap().iter().sum::<f32>() / p.len() as f32;
    let (on, off) = (mean(&shell), mean(&empty));
    assert!(on > off, "σ on the sphere {on} not above empty space's {off}");
    // A crop box: one holding the whole cube renders what no box does, bit for bit; one off
    // to the side renders nothing; a box that is not one is refused.
    let eye = wgnerf::glam::DVec3::new(0.0, -4.0, 2.5);
    let camera =
        wgnerf::Camera::look_at(eye, wgnerf::glam::DVec3::ZERO, wgnerf::glam::DVec3::Z, 60.0, 24, 24);
    let whole = model.render(&camera).unwrap();
    assert!(whole.opacity.iter().any(|&a| a > 0.5), "the view shows the scene");
    let bits = |v: &wgnerf::RenderedView| {
        v.rgb.iter().flatten().chain(&v.opacity).map(|x| x.to_bits()).collect::<Vec<_>>()
    };
    let aabb = |lo: [f64; 3], hi: [f64; 3]| Some(wgnerf::dataset::Aabb { lo, hi });
    model.set_crop(aabb([-100.0; 3], [100.0; 3])).unwrap();
    assert_eq!(
        bits(&model.render(&camera).unwrap()),
        bits(&whole),
        "a crop around the cube changes the render"
    );
    let c = cube.lo.map(|l| l as f64 + cube.size as f64 * 0.5);
    model.set_crop(aabb([c[0] + 0.3, c[1], c[2]], [c[0] + 0.31, c[1] + 0.01, c[2] + 0.01])).unwrap();
    let empty = model.render(&camera).unwrap();
    assert!(empty.opacity.iter().all(|&a| a < 0.05), "a tiny box shows little");
    assert!(model.set_crop(aabb([0.0; 3], [1.0, f64::NAN, 1.0])).is_err(), "a NaN corner");
    assert!(model.set_crop(aabb([0.0; 3], [1.0, 0.0, 1.0])).is_err(), "an empty box");
    model.set_crop(None).unwrap();

    // 40 steps leave the densities low: a threshold between their extremes has a surface.
    let (lo, hi) = sigma.iter().fold((f32::MAX, 0f32), |(a, b), &s| (a.min(s), b.max(s)));
    let threshold = format!("{}", (lo + hi) / 2.0);

    let ply = d.join("mesh.ply");
    let p = ply.to_str().unwrap();
    let said = ok(&run(
        "export",
        &["mesh", "--checkpoint", r, "--out", p, "--resolution", "32", "--threshold", &threshold],
    ));
    assert!(said.contains("32³ grid") && said.contains("32768 points"), "{said}");
    assert!(said.contains("triangles"), "{said}");
    let (vertices, faces) = read_ply(&ply);
    assert!(!faces.is_empty(), "no triangles at σ = {threshold}:\n{said}");
    assert!(said.contains(&format!("{} triangles", faces.len())), "{said}");
    let inside = |v: &[f32; 3]| (0..3).all(|a| v[a] >= cube.lo[a] && v[a] <= cube.lo[a] + cube.size);
    assert!(
        vertices.iter().all(|v| v.iter().all(|c| c.is_finite()) && inside(v)),
        "a vertex outside the cube"
    );
    assert!(faces.iter().flatten().all(|&i| (i as usize) < vertices.len()));
    // --crop: the surface ends at the box (within a grid cell), where the whole mesh goes on.
    let mid = cube.lo[0] + cube.size * 0.5;
    let crop = format!("{},-100,-100,{mid},100,100", cube.lo[0] - 1.0);
    let cropped = d.join("cropped.ply");
    #[rustfmt::skip]
    let args = [
        "mesh", "--checkpoint", r, "--out", cropped.to_str().unwrap(), "--resolution", "32",
        "--threshold", &threshold, "--crop", &crop,
    ];
    ok(&run("export", &args));
    let (kept, _) = read_ply(&cropped);
    let cell = cube.size / 31.0;
    assert!(!kept.is_empty() && kept.iter().all(|v| v[0] <= mid + cell), "a vertex past the crop box");
    assert!(vertices.iter().any(|v| v[0] > mid + cell), "the whole mesh reaches past the box's face");
    let out = run("export", &["mesh", "--checkpoint", r, "--out", p, "--crop", "0,0,0,1,1"]);
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "clap refuses a box of five numbers:\n{err}");
    assert!(err.contains("--crop") && err.contains("six"), "{err}");

    refused(
        &run("export", &["mesh", "--checkpoint", r, "--out", p, "--resolution", "5"]),
        "--resolution 5",
        "16..=1024",
    );
    refused(
        &run("export", &["mesh", "--checkpoint", r, "--out", p, "--threshold", "nan"]),
        "--threshold NaN",
        "finite",
    );
    refused(
        &run("export", &["mesh", "--checkpoint", r, "--out", p, "--threshold", "-1"]),
        "--threshold -1",
        "finite",
    );
    // --out is checked before any work: a folder, a path under a file, empty.
    refused(
        &run("export", &["mesh", "--checkpoint", r, "--out", d.to_str().unwrap()]),
        "export",
        "is a folder",
    );
    let under = d.join("mesh.ply/inside.ply");
    refused(&run("export", &["mesh", "--checkpoint", r, "--out", under.to_str().unwrap()]), "mesh.ply", "");
    let out = run("export", &["mesh", "--checkpoint", r, "--out", ""]);
    assert_eq!(out.status.code(), Some(2), "clap refuses an empty --out");
    assert!(String::from_utf8_lossy(&out.stderr).contains("--out"));
    // A file wgnerf did not write is not overwritten.
    let theirs = d.join("theirs.ply");
    std::fs::write(&theirs, "ply\nmine").unwrap();
    refused(
        &run("export", &["mesh", "--checkpoint", r, "--out", theirs.to_str().unwrap()]),
        "theirs.ply",
        "not a mesh wgnerf wrote",
    );
    assert_eq!(std::fs::read_to_string(&theirs).unwrap(), "ply\nmine");
    // SIGINT while the densities are sampled ends it at once with 130 (128 + SIGINT).
    let mut child = Command::new(env!("CARGO_BIN_EXE_wgnerf"))
        .args(["export", "mesh", "--checkpoint", r, "--out", p, "--resolution", "512"])
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    let mut stderr = std::io::BufReader::new(child.stderr.take().unwrap());
    let mut line = String::new();
    while !line.starts_with("meshing step") {
        line.clear();
        assert!(std::io::BufRead::read_line(&mut stderr, &mut line).unwrap() > 0, "export ended first");
    }
    let t0 = std::time::Instant::now();
    assert!(Command::new("kill").args(["-INT", &child.id().to_string()]).status().unwrap().success());
    let status = child.wait().unwrap();
    assert_eq!(status.code(), Some(130), "SIGINT during the densities");
    let mut rest = String::new();
    std::io::Read::read_to_string(&mut stderr, &mut rest).unwrap();
    // Stopped between slices, not by the watchdog's grace period.
    assert!(rest.contains("SIGINT: stopped (no mesh was written)"), "{rest}");
    assert!(t0.elapsed().as_secs_f64() < 10.0, "stopped after {:?}", t0.elapsed());
    // A folder without a checkpoint says why.
    let empty = d.join("no-run");
    std::fs::create_dir_all(&empty).unwrap();
    refused(
        &run("export", &["mesh", "--checkpoint", empty.to_str().unwrap(), "--out", p]),
        "no-run",
        "neither a checkpoint",
    );
    let missing = d.join("nowhere.wgnerf");
    let m = missing.to_str().unwrap();
    refused(&run("export", &["mesh", "--checkpoint", m, "--out", p]), "nowhere.wgnerf", "No such file");
}

#[test]
fn export_mesh_refuses_a_seed_checkpoint() {
    let d = scratch("seed");
    // The seed model at step 0: no training needed to be refused.
    let model = wgnerf::models::ModelConfig::Seed(Default::default());
    let state = model.initial_state().unwrap();
    let file = d.join("seed.wgnerf");
    wgnerf::Checkpoint { model, state, occupancy: None, seconds: None }.save(&file).unwrap();
    let out = run(
        "export",
        &["mesh", "--checkpoint", file.to_str().unwrap(), "--out", d.join("m.ply").to_str().unwrap()],
    );
    refused(&out, "seed.wgnerf", "export mesh needs an ngp checkpoint");
}
