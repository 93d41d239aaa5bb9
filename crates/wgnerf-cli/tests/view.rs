//! The viewer as a person and a test drive it, under Xvfb on whatever adapter the machine
//! has (lavapipe in CI): its screenshot is `render`'s picture of the same camera, a scripted
//! drag moves the camera, the path editor writes what `render --camera-path` renders, and
//! without a display it says so in one line.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};
use std::sync::OnceLock;

fn scratch(name: &str) -> PathBuf {
    let dir = Path::new(env!("CARGO_TARGET_TMPDIR")).join(format!("view-{name}"));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

fn ok(out: Output) -> Output {
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "exit {:?}, stderr:\n{err}", out.status.code());
    out
}

/// A short ngp run on the built-in scene (64×64 views), trained once for every test.
fn run_folder() -> &'static Path {
    static RUN: OnceLock<PathBuf> = OnceLock::new();
    RUN.get_or_init(|| {
        let d = scratch("run");
        let out = Command::new(env!("CARGO_BIN_EXE_train"))
            .args(["--out", d.to_str().unwrap(), "--steps", "60", "--eval-every", "0", "--no-final-eval"])
            .output()
            .unwrap();
        ok(out);
        d
    })
}

/// `view` with `args`, in a virtual X display of its own.
fn view(args: &[&str]) -> Output {
    let xvfb = Command::new("xvfb-run")
        .args(["-a", "-s", "-screen 0 1024x768x24", env!("CARGO_BIN_EXE_view")])
        .args(args)
        .output();
    xvfb.unwrap_or_else(|e| panic!("the viewer's tests need xvfb-run (apt-get install xvfb): {e}"))
}

fn rgb(path: &Path) -> image::RgbImage {
    image::open(path).unwrap_or_else(|e| panic!("{}: {e}", path.display())).to_rgb8()
}

fn psnr(a: &image::RgbImage, b: &image::RgbImage) -> f64 {
    assert_eq!(a.dimensions(), b.dimensions());
    let se: f64 = a.as_raw().iter().zip(b.as_raw()).map(|(&x, &y)| (x as f64 - y as f64).powi(2)).sum();
    let mse = se / a.as_raw().len() as f64;
    10.0 * (255.0f64.powi(2) / mse.max(1e-12)).log10()
}

#[test]
fn the_screenshot_is_the_render_of_the_same_camera() {
    let run = run_folder();
    let d = scratch("screenshot");
    let shot = d.join("shot.png");
    ok(view(&[
        "--checkpoint",
        run.to_str().unwrap(),
        "--size",
        "112x112",
        "--screenshot",
        shot.to_str().unwrap(),
    ]));
    let rendered = d.join("render");
    ok(Command::new(env!("CARGO_BIN_EXE_render"))
        .args(["--checkpoint", run.to_str().unwrap(), "--split", "val", "--limit", "1"])
        .args(["--width", "112", "--height", "112", "--out", rendered.to_str().unwrap()])
        .output()
        .unwrap());
    let first = std::fs::read_dir(&rendered)
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().is_some_and(|e| e == "png") && !p.to_string_lossy().contains("depth"))
        .min()
        .expect("render wrote a view");
    let (a, b) = (rgb(&shot), rgb(&first));
    let db = psnr(&a, &b);
    eprintln!("screenshot against render: {db:.1} dB");
    assert!(db >= 40.0, "the screenshot differs from render's view: {db:.1} dB");
    // Not a blank pair: the view holds the scene.
    let grey: Vec<u8> = a.pixels().map(|p| p[1]).collect();
    assert!(grey.iter().max().unwrap() - grey.iter().min().unwrap() > 40, "a flat screenshot");
}

/// `view --crop` shows what `render --crop` renders, and the box hides part of the scene.
#[test]
fn the_crop_box_hides_the_same_in_the_viewer_and_in_render() {
    let run = run_folder();
    let d = scratch("crop");
    // The built-in scene's cube is [-1, 1]³; the box cuts its large sphere (centre x = 0.25).
    let crop = "-1,-1,-1,0.25,1,1";
    let shot = d.join("shot.png");
    let r = run.to_str().unwrap();
    ok(view(&[
        "--checkpoint",
        r,
        "--size",
        "112x112",
        "--crop",
        crop,
        "--screenshot",
        shot.to_str().unwrap(),
    ]));
    let render = |name: &str, extra: &[&str]| {
        let out = d.join(name);
        ok(Command::new(env!("CARGO_BIN_EXE_render"))
            .args(["--checkpoint", r, "--split", "val", "--limit", "1", "--width", "112", "--height", "112"])
            .args(["--out", out.to_str().unwrap()])
            .args(extra)
            .output()
            .unwrap());
        let first = std::fs::read_dir(&out)
            .unwrap()
            .map(|e| e.unwrap().path())
            .filter(|p| {
                p.extension().is_some_and(|e| e == "png")
                    && !p.to_string_lossy().contains("depth")
                    && !p.to_string_lossy().contains("compare")
            })
            .min()
            .expect("render wrote a view");
        rgb(&first)
    };
    let (cropped, whole) = (render("cropped", &["--crop", crop]), render("whole", &[]));
    let (same, cut) = (psnr(&rgb(&shot), &cropped), psnr(&cropped, &whole));
    eprintln!(
        "cropped screenshot against render --crop: {same:.1} dB; against the uncropped render: {cut:.1} dB"
    );
    assert!(same >= 40.0, "the cropped screenshot differs from render --crop's view: {same:.1} dB");
    assert!(cut < 30.0, "the crop box hides little: {cut:.1} dB from the whole view");
}

#[test]
fn a_scripted_drag_moves_the_camera_and_the_saved_path_renders() {
    let run = run_folder();
    let d = scratch("script");
    let path = d.join("path.json");
    // Keyframes before and after a drag (well right of the panel), then the path saved.
    let script = serde_json::json!([
        {"t": 0.0, "action": "add keyframe"},
        {"t": 0.2, "move": [400, 300]},
        {"t": 0.4, "press": "left"},
        {"t": 0.6, "move": [430, 300]},
        {"t": 0.8, "move": [460, 290]},
        {"t": 1.0, "release": "left"},
        {"t": 1.2, "action": "add keyframe"},
        {"t": 1.4, "action": "save path", "path": path},
        {"t": 1.6, "action": "quit"},
    ]);
    let script_file = d.join("script.json");
    std::fs::write(&script_file, script.to_string()).unwrap();
    ok(view(&[
        "--checkpoint",
        run.to_str().unwrap(),
        "--size",
        "480x360",
        "--script",
        script_file.to_str().unwrap(),
    ]));
    let cams = wgnerf::camera_path::read_camera_path(&path).unwrap();
    assert_eq!(cams.len(), 49, "two keyframes 2 s apart at 24 fps");
    assert_eq!((cams[0].width, cams[0].height), (480, 360));
    let (first, last) = (cams[0].origin(), cams[cams.len() - 1].origin());
    let turned = first.normalize().dot(last.normalize()).clamp(-1.0, 1.0).acos().to_degrees();
    assert!((first - last).length() > 0.1, "the drag did not move the camera ({first} to {last})");
    eprintln!("the drag turned the camera by {turned:.1}° about the origin");
    let frames = d.join("frames");
    ok(Command::new(env!("CARGO_BIN_EXE_render"))
        .args(["--checkpoint", run.to_str().unwrap(), "--camera-path", path.to_str().unwrap()])
        .args(["--width", "48", "--height", "36", "--limit", "2", "--out", frames.to_str().unwrap()])
        .output()
        .unwrap());
    assert!(frames.join("frame_0000.png").is_file());
}

#[test]
fn without_a_display_it_says_so() {
    let run = run_folder();
    let out = Command::new(env!("CARGO_BIN_EXE_view"))
        .args(["--checkpoint", run.to_str().unwrap()])
        .env_remove("DISPLAY")
        .env_remove("WAYLAND_DISPLAY")
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(1), "{err}");
    let line =
        err.lines().find(|l| l.starts_with("error: ")).unwrap_or_else(|| panic!("no error line in:\n{err}"));
    assert!(line.contains("DISPLAY") && line.contains("WAYLAND_DISPLAY"), "{line}");
    assert!(!err.contains("panicked"), "{err}");
}

#[test]
fn train_view_watches_the_run_and_closing_it_stops_nothing() {
    let d = scratch("live");
    let (run, shot) = (d.join("run"), d.join("live.png"));
    let script = serde_json::json!([
        {"t": 0.5, "action": "save view", "path": shot},
        {"t": 1.7, "action": "quit"},
    ]);
    let script_file = d.join("script.json");
    std::fs::write(&script_file, script.to_string()).unwrap();
    let out = Command::new("xvfb-run")
        .args(["-a", "-s", "-screen 0 1024x900x24", env!("CARGO_BIN_EXE_train")])
        .args(["--out", run.to_str().unwrap(), "--steps", "80", "--eval-every", "40", "--no-final-eval"])
        .args(["--view", "--view-size", "200x150", "--view-script", script_file.to_str().unwrap()])
        .output()
        .unwrap_or_else(|e| panic!("the viewer's tests need xvfb-run (apt-get install xvfb): {e}"));
    let out = ok(out);
    let err = String::from_utf8_lossy(&out.stderr);
    let grey: Vec<u8> = rgb(&shot).pixels().map(|p| p[1]).collect();
    assert!(grey.iter().max().unwrap() - grey.iter().min().unwrap() > 40, "a flat live view");
    // Training went on to its last step after the window closed.
    let ck = wgnerf::Checkpoint::load(&run).unwrap();
    assert_eq!(ck.state.step, 80, "stderr:\n{err}");
}

/// A view no render takes (a window so wide that its rays spread over a half-space) gets no
/// screenshot, with an error saying why, instead of a wait for a view that never comes.
#[test]
fn a_screenshot_of_a_view_no_render_takes_is_refused() {
    let run = run_folder();
    let shot = scratch("wide").join("wide.png");
    let out = Command::new("xvfb-run")
        .args(["-a", "-s", "-screen 0 4100x600x24", env!("CARGO_BIN_EXE_view")])
        .args(["--checkpoint", run.to_str().unwrap(), "--size", "4000x16"])
        .args(["--screenshot", shot.to_str().unwrap()])
        .output()
        .expect("the viewer's tests need xvfb-run (apt-get install xvfb)");
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(1), "{err}");
    assert!(err.contains("cannot be drawn: focal length fx"), "{err}");
    assert!(!shot.exists(), "a screenshot was written");
}
