//! `wgnerf prepare` with the real COLMAP: frames of a textured room around the built-in solids,
//! ray-traced on the CPU with known cameras, go through feature extraction, matching and the
//! mapper. The recovered poses, aligned to the truth by a similarity, are within 1° and 1% of
//! the scene's size, and a model trained on the prepared folder scores within 1 dB of one
//! trained on the same images with the true poses. Needs `colmap` on PATH (`.ci/setup`
//! installs it).

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

use wgnerf::glam::{DMat3, DQuat, DVec3};
use wgnerf::Camera;

fn scratch(name: &str) -> PathBuf {
    let dir = Path::new(env!("CARGO_TARGET_TMPDIR")).join(format!("prepare-{name}"));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

fn ok(out: Output) -> String {
    let err = String::from_utf8_lossy(&out.stderr).into_owned();
    assert!(out.status.success(), "failed:\n{err}");
    err
}

fn wgnerf(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_wgnerf")).args(args).output().unwrap()
}

/// The similarity (scale, rotation, translation) taking `from`'s camera centres onto `to`'s,
/// the rotation the mean of the cameras' own (each camera's orientation gives one).
fn similarity(from: &[Camera], to: &[Camera]) -> (f64, DQuat, DVec3) {
    let rot = |c: &Camera| DQuat::from_mat3(&DMat3::from_mat4(c.c2w));
    let mut sum = DVec3::ZERO.extend(0.0);
    let first = rot(&to[0]) * rot(&from[0]).inverse();
    for (f, t) in from.iter().zip(to) {
        let q = rot(t) * rot(f).inverse();
        // q and -q are one rotation: sum them on one side.
        let q = if q.dot(first) < 0.0 { -q } else { q };
        sum += DVec3::new(q.x, q.y, q.z).extend(q.w);
    }
    let r = DQuat::from_xyzw(sum.x, sum.y, sum.z, sum.w).normalize();
    let mean = |cs: &[Camera]| cs.iter().map(Camera::origin).sum::<DVec3>() / cs.len() as f64;
    let (mf, mt) = (mean(from), mean(to));
    let (mut num, mut den) = (0.0, 0.0);
    for (f, t) in from.iter().zip(to) {
        let a = r * (f.origin() - mf);
        num += a.dot(t.origin() - mt);
        den += a.length_squared();
    }
    let s = num / den;
    (s, r, mt - s * (r * mf))
}

#[test]
fn prepare_recovers_the_poses_of_a_rendered_capture() {
    if Command::new("colmap").arg("help").output().is_err() {
        panic!("this test runs the real COLMAP: install it (apt-get install colmap; .ci/setup does)");
    }
    let d = scratch("capture");
    let photos = d.join("photos");
    std::fs::create_dir_all(&photos).unwrap();
    let radius = 2.2;
    let truth = wgnerf::scene::capture(32, 320, 240, radius);
    for v in &truth {
        let img = v.image.as_ref().unwrap();
        let rgb: Vec<u8> = img.rgba.chunks(4).flat_map(|p| [p[0], p[1], p[2]]).collect();
        image::RgbImage::from_raw(img.width, img.height, rgb)
            .unwrap()
            .save(photos.join(format!("{}.png", v.name)))
            .unwrap();
    }
    let ds = d.join("dataset");
    let said = ok(wgnerf(&["prepare", photos.to_str().unwrap(), "--out", ds.to_str().unwrap()]));
    eprintln!("{said}");
    assert!(said.contains("registered 32 of 32 images (100%)"), "{said}");
    for f in ["sparse/0/images.bin", "transforms.json", "logs/colmap_mapper.log", "prepare.json"] {
        assert!(ds.join(f).is_file(), "no {f} in the dataset");
    }
    // transforms.json holds every frame, for other tools; wgnerf reads the COLMAP model.
    let transforms: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(ds.join("transforms.json")).unwrap()).unwrap();
    assert_eq!(transforms["frames"].as_array().unwrap().len(), 32);

    let mut opts = wgnerf::LoadOptions::default();
    opts.holdout_every = 0;
    let loaded = wgnerf::dataset::load_with(&ds, None, &opts).unwrap();
    assert_eq!(loaded.train.len(), 32);
    let by_name = |name: &str| truth.iter().find(|t| t.name == name).unwrap().camera.clone();
    let est: Vec<Camera> = loaded.train.iter().map(|v| v.camera.clone()).collect();
    let tru: Vec<Camera> = loaded.train.iter().map(|v| by_name(&v.name)).collect();
    let (s, r, t) = similarity(&est, &tru);
    let rot = |c: &Camera| DQuat::from_mat3(&DMat3::from_mat4(c.c2w));
    // The scene's size: the room the cameras see, 2 ROOM_HALF across.
    let size = 2.0 * wgnerf::scene::ROOM_HALF;
    let (mut worst_deg, mut worst_rel) = (0f64, 0f64);
    for (e, g) in est.iter().zip(&tru) {
        let deg = (rot(g) * (r * rot(e)).inverse()).to_axis_angle().1.to_degrees();
        let deg = deg.min(360.0 - deg);
        let rel = (s * (r * e.origin()) + t - g.origin()).length() / size;
        worst_deg = worst_deg.max(deg);
        worst_rel = worst_rel.max(rel);
    }
    eprintln!(
        "recovered poses: worst rotation {worst_deg:.3}°, worst position {:.3}% of the room",
        worst_rel * 100.0
    );
    assert!(worst_deg < 1.0, "a camera's rotation is {worst_deg:.3}° off");
    assert!(worst_rel < 0.01, "a camera's position is {:.3}% of the room off", worst_rel * 100.0);

    // Training on the prepared poses against training on the true ones: the same views (the
    // loader's undistorted images), the recovered cameras brought into the truth's frame by the
    // similarity so that both runs fit the same box, through the same loader.
    let aligned: Vec<wgnerf::View> = loaded
        .train
        .iter()
        .zip(&est)
        .map(|(v, e)| {
            let rotation = DMat3::from_quat(r) * DMat3::from_mat4(e.c2w);
            let origin = s * (r * e.origin()) + t;
            let c2w = wgnerf::glam::DMat4::from_cols(
                rotation.x_axis.extend(0.0),
                rotation.y_axis.extend(0.0),
                rotation.z_axis.extend(0.0),
                origin.extend(1.0),
            );
            wgnerf::View { camera: Camera { c2w, ..e.clone() }, ..v.clone() }
        })
        .collect();
    let truthful: Vec<wgnerf::View> =
        loaded.train.iter().map(|v| wgnerf::View { camera: by_name(&v.name), ..v.clone() }).collect();
    let psnr = |name: &str, views: &[wgnerf::View]| -> f64 {
        let dir = d.join(name);
        write_colmap_text(&dir, views);
        let run = d.join(format!("{name}-run"));
        #[rustfmt::skip]
        let args = [
            "train", "--data", dir.to_str().unwrap(), "--out", run.to_str().unwrap(), "--downscale", "2",
            "--steps", "150", "--eval-every", "0", "--log-every", "50",
        ];
        let err = ok(wgnerf(&args));
        // A COLMAP capture models the space beyond its sparse points' box by default.
        assert!(err.contains("goes on beyond its box"), "no contraction warning:\n{err}");
        let config: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(run.join("config.json")).unwrap()).unwrap();
        assert_eq!(config["model"]["contract"].as_bool(), Some(true));
        let summary: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(run.join("summary.json")).unwrap()).unwrap();
        summary["val_psnr"].as_f64().unwrap_or_else(|| panic!("no val_psnr in {summary}"))
    };
    let (prepared, true_poses) = (psnr("prepared", &aligned), psnr("true", &truthful));
    eprintln!("held out after 150 steps: {prepared:.2} dB on the prepared poses, {true_poses:.2} dB on the true ones");
    assert!(prepared > true_poses - 1.0, "the prepared poses train {:.2} dB worse", true_poses - prepared);
}

/// `views` as a COLMAP text model (a PINHOLE camera each, no points) beside PNG images.
fn write_colmap_text(dir: &Path, views: &[wgnerf::View]) {
    let (images, sparse) = (dir.join("images"), dir.join("sparse/0"));
    std::fs::create_dir_all(&images).unwrap();
    std::fs::create_dir_all(&sparse).unwrap();
    let (mut cameras, mut poses) = (String::new(), String::new());
    for (i, v) in views.iter().enumerate() {
        let (c, img) = (&v.camera, v.image.as_ref().unwrap());
        let name = format!("{}.png", v.name);
        let rgb: Vec<u8> = img.rgba.chunks(4).flat_map(|p| [p[0], p[1], p[2]]).collect();
        image::RgbImage::from_raw(img.width, img.height, rgb).unwrap().save(images.join(&name)).unwrap();
        cameras +=
            &format!("{} PINHOLE {} {} {} {} {} {}\n", i + 1, c.width, c.height, c.fx, c.fy, c.cx, c.cy);
        let w2c = c.c2w.inverse();
        let q = DQuat::from_mat3(&DMat3::from_mat4(w2c)).normalize();
        let tr = w2c.w_axis;
        poses += &format!(
            "{} {} {} {} {} {} {} {} {} {name}\n\n",
            i + 1,
            q.w,
            q.x,
            q.y,
            q.z,
            tr.x,
            tr.y,
            tr.z,
            i + 1
        );
    }
    std::fs::write(sparse.join("cameras.txt"), cameras).unwrap();
    std::fs::write(sparse.join("images.txt"), poses).unwrap();
    std::fs::write(sparse.join("points3D.txt"), "").unwrap();
}

/// A video: ffmpeg's candidates, the sharpest of each window kept, then COLMAP on them.
#[test]
fn prepare_takes_frames_from_a_video() {
    let d = scratch("video");
    let photos = d.join("photos");
    std::fs::create_dir_all(&photos).unwrap();
    for (i, v) in wgnerf::scene::capture(30, 320, 240, 2.2).iter().enumerate() {
        let img = v.image.as_ref().unwrap();
        let rgb: Vec<u8> = img.rgba.chunks(4).flat_map(|p| [p[0], p[1], p[2]]).collect();
        image::RgbImage::from_raw(img.width, img.height, rgb)
            .unwrap()
            .save(photos.join(format!("f_{i:04}.png")))
            .unwrap();
    }
    let video = d.join("walk.mp4");
    let made = Command::new("ffmpeg")
        .args(["-hide_banner", "-loglevel", "error", "-y", "-framerate", "10", "-i"])
        .arg(photos.join("f_%04d.png"))
        .args(["-c:v", "mpeg4", "-q:v", "2"])
        .arg(&video)
        .output()
        .unwrap_or_else(|e| panic!("this test needs ffmpeg (apt-get install ffmpeg; .ci/setup does): {e}"));
    ok(made);
    let ds = d.join("dataset");
    let said =
        ok(wgnerf(&["prepare", video.to_str().unwrap(), "--out", ds.to_str().unwrap(), "--frames", "12"]));
    eprintln!("{said}");
    let frames = std::fs::read_dir(ds.join("images")).unwrap().count();
    assert_eq!(frames, 12, "--frames 12 keeps 12 frames");
    assert!(said.contains("sequential_matcher: done"), "a video's frames are matched in sequence:\n{said}");
    assert!(said.contains("registered 1") && said.contains("of 12 images"), "{said}");
    assert!(ds.join("sparse/0/cameras.bin").is_file() && ds.join("transforms.json").is_file());
    // Again into the same folder: refused without --overwrite, made again with it.
    let again =
        wgnerf(&["prepare", video.to_str().unwrap(), "--out", ds.to_str().unwrap(), "--frames", "12"]);
    assert_eq!(again.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&again.stderr).contains("--overwrite"));
    // Its record lists what it made; --overwrite refuses (before any work) to remove a file
    // added since, naming it, and keeps it.
    let record = std::fs::read_to_string(ds.join(".wgnerf-prepare")).unwrap();
    assert!(record.lines().any(|l| l == "sparse/0/cameras.bin") && record.contains("images/"), "{record}");
    std::fs::write(ds.join("images/mine.jpg"), "mine").unwrap();
    let args = ["prepare", video.to_str().unwrap(), "--out", ds.to_str().unwrap(), "--overwrite"];
    let refused = wgnerf(&args);
    let err = String::from_utf8_lossy(&refused.stderr);
    assert_eq!(refused.status.code(), Some(1), "{err}");
    assert!(err.contains("did not make") && err.contains("images/mine.jpg"), "{err}");
    assert_eq!(std::fs::read_to_string(ds.join("images/mine.jpg")).unwrap(), "mine");
    assert!(ds.join("sparse/0/cameras.bin").is_file(), "a refused --overwrite removes nothing");
    // Without it, --overwrite makes the dataset again, beside a file of the user's elsewhere.
    std::fs::remove_file(ds.join("images/mine.jpg")).unwrap();
    std::fs::write(ds.join("notes.txt"), "mine").unwrap();
    ok(wgnerf(&[&args[..], &["--frames", "12"]].concat()));
    assert_eq!(std::fs::read_dir(ds.join("images")).unwrap().count(), 12);
    assert!(ds.join("sparse/0/cameras.bin").is_file() && ds.join("transforms.json").is_file());
    assert_eq!(std::fs::read_to_string(ds.join("notes.txt")).unwrap(), "mine");
}

/// One line for what is missing or wrong, before any work.
#[test]
fn prepare_says_what_is_missing() {
    let d = scratch("missing");
    let one_line = |out: Output, says: &str| {
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(1), "{err}");
        let lines: Vec<&str> = err.lines().filter(|l| l.starts_with("error: ")).collect();
        assert_eq!(lines.len(), 1, "{err}");
        assert!(lines[0].contains(says), "'{}' does not say '{says}'", lines[0]);
    };
    let out = Command::new(env!("CARGO_BIN_EXE_wgnerf"))
        .args(["prepare", d.to_str().unwrap(), "--out", d.join("ds").to_str().unwrap()])
        .env("PATH", "")
        .output()
        .unwrap();
    one_line(out, "apt-get install colmap");
    one_line(
        wgnerf(&[
            "prepare",
            d.join("nowhere.mp4").to_str().unwrap(),
            "--out",
            d.join("ds").to_str().unwrap(),
        ]),
        "neither a video file nor a folder",
    );
    // A folder wgnerf did not write is never touched.
    let theirs = d.join("theirs");
    std::fs::create_dir_all(&theirs).unwrap();
    std::fs::write(theirs.join("notes.txt"), "mine").unwrap();
    std::fs::create_dir_all(d.join("photos")).unwrap();
    one_line(
        wgnerf(&[
            "prepare",
            d.join("photos").to_str().unwrap(),
            "--out",
            theirs.to_str().unwrap(),
            "--overwrite",
        ]),
        "did not write",
    );
    assert_eq!(std::fs::read_to_string(theirs.join("notes.txt")).unwrap(), "mine");
}
