//! `prepare`: from a video or a folder of photos to a dataset wgnerf trains on. Frames come
//! from ffmpeg (the sharpest of each window of candidates); COLMAP, run as the external tool it
//! is, extracts features, matches them and maps: `sparse/0` beside `images/`, the layout the
//! COLMAP loader reads, with a `transforms.json` beside them for other tools. Each stage shows
//! its progress and keeps its log in `DATASET/logs/`.

use std::io::{BufRead, IsTerminal};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use clap::{Parser, ValueEnum};
use serde_json::{json, Value};
use wgnerf::{Error, Result};

use crate::signals::Signals;

#[derive(Parser, Debug, Clone)]
#[command(
    name = "prepare",
    version,
    about = "Make a dataset from a video or a folder of photos (ffmpeg, COLMAP)."
)]
pub struct PrepareArgs {
    /// A video file (anything ffmpeg reads) or a folder of images.
    pub input: PathBuf,
    /// The dataset folder to write: images/, sparse/0/, transforms.json, logs/.
    #[arg(long, value_name = "DATASET")]
    pub out: PathBuf,
    #[arg(long, value_name = "N", default_value_t = 100,
          value_parser = clap::value_parser!(u32).range(FRAMES.0 as i64..=FRAMES.1 as i64),
          help = format!("Frames to take from a video, {} to {}: the sharpest of each of N equal windows", FRAMES.0, FRAMES.1))]
    pub frames: u32,
    #[arg(long, help = format!(
        "How COLMAP matches images [a video's frames: sequential; photos: exhaustive up to {EXHAUSTIVE_MAX} \
         of them, sequential beyond]"
    ))]
    pub matcher: Option<Matcher>,
    /// The longest side, in pixels, of the images COLMAP sees and the dataset keeps (larger
    /// ones are shrunk; --downscale in train shrinks further).
    #[arg(long, value_name = "PIXELS", default_value_t = 1600, value_parser = clap::value_parser!(u32).range(64..=16384))]
    pub max_size: u32,
    /// The camera model COLMAP fits, one camera shared by all images: COLMAP's own default,
    /// one focal length and one radial term, is the stable one on small sets (OPENCV's two
    /// focal lengths drifted 5× apart on a 32-frame arc).
    #[arg(long, default_value = "SIMPLE_RADIAL", value_parser = ["SIMPLE_RADIAL", "OPENCV", "PINHOLE", "SIMPLE_PINHOLE"])]
    pub camera_model: String,
    /// Start again in an --out that `prepare` wrote before (its files only are removed).
    #[arg(long)]
    pub overwrite: bool,
}

/// COLMAP's matchers.
#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub enum Matcher {
    /// Each image with its neighbours in name order (video frames, photos taken in a walk).
    Sequential,
    /// Every pair (a small set, in any order).
    Exhaustive,
}

/// Photos matched exhaustively by default at most (pairs grow with the square).
const EXHAUSTIVE_MAX: usize = 200;
/// The fewest and most frames `--frames` may take from a video.
const FRAMES: (u32, u32) = (8, 5000);
/// Candidate frames a video gives per frame kept.
const CANDIDATES: u32 = 3;
/// What `prepare` writes in --out (`candidates` while it picks a video's frames), and only
/// that is removed by --overwrite.
const OURS: [&str; 7] =
    ["images", "candidates", "sparse", "logs", "database.db", "transforms.json", "prepare.json"];

pub fn run(args: PrepareArgs) -> Result<()> {
    let signals =
        Signals::install("the dataset folder is left unfinished; run prepare again with --overwrite")?;
    let colmap = tool(
        "colmap",
        "apt-get install colmap (Debian, Ubuntu), brew install colmap (macOS), or colmap.github.io",
    )?;
    let ffmpeg = if args.input.is_file() {
        Some(tool(
            "ffmpeg",
            "apt-get install ffmpeg (Debian, Ubuntu), brew install ffmpeg (macOS), or ffmpeg.org",
        )?)
    } else if args.input.is_dir() {
        None
    } else {
        return Err(Error::bad_file(&args.input, "is neither a video file nor a folder of images"));
    };
    claim_out(&args.out, args.overwrite)?;
    // Whatever ends it (an error, a signal), the files made so far are recorded as prepare's:
    // only those may --overwrite remove.
    let recorded = args.out.clone();
    signals.before_exit(move || {
        let _ = record_files(&recorded);
    });
    let made = make(&args, &colmap, ffmpeg.as_deref(), &signals);
    let recorded = record_files(&args.out);
    // The stages' own error comes first; a record that could not be written is the next.
    made.and(recorded)
}

/// The stages into the claimed --out: frames or photos, COLMAP, transforms.json.
fn make(args: &PrepareArgs, colmap: &Path, ffmpeg: Option<&Path>, signals: &Signals) -> Result<()> {
    let out = &args.out;
    let images = out.join("images");
    let logs = out.join("logs");
    for d in [&images, &logs] {
        std::fs::create_dir_all(d).map_err(|e| Error::io(d, e))?;
    }
    write_marker(out, args)?;
    let mut times = Vec::new();
    let t = Instant::now();
    let n = match ffmpeg {
        Some(ffmpeg) => frames_from_video(ffmpeg, args, &images, &logs, signals)?,
        None => photos_from_folder(&args.input, &images, args.max_size, signals)?,
    };
    times.push(("frames", t.elapsed()));
    record_files(out)?;
    eprintln!("{n} images in {} ({:.1} s)", images.display(), t.elapsed().as_secs_f64());
    if n < 3 {
        return Err(Error::bad_file(&args.input, format!("gives {n} images: COLMAP needs at least 3")));
    }
    let matcher = args.matcher.unwrap_or(if ffmpeg.is_some() || n > EXHAUSTIVE_MAX {
        Matcher::Sequential
    } else {
        Matcher::Exhaustive
    });
    let db = out.join("database.db");
    let (db_s, images_s) = (path_arg(&db), path_arg(&images));
    let threads = std::thread::available_parallelism().map_or(1, |n| n.get()).to_string();
    let stages: Vec<(&str, Vec<String>)> = vec![
        (
            "feature_extractor",
            args_of(&[
                "--database_path",
                &db_s,
                "--image_path",
                &images_s,
                "--ImageReader.single_camera",
                "1",
                "--ImageReader.camera_model",
                &args.camera_model,
                "--SiftExtraction.use_gpu",
                "0",
                "--SiftExtraction.num_threads",
                &threads,
            ]),
        ),
        {
            let (stage, own) = match matcher {
                Matcher::Sequential => ("sequential_matcher", ["--SequentialMatching.overlap", "10"]),
                // Blocks of 10 images: COLMAP reports each pair of blocks, a progress count
                // for sets smaller than its default block of 50.
                Matcher::Exhaustive => ("exhaustive_matcher", ["--ExhaustiveMatching.block_size", "10"]),
            };
            let common = [
                "--database_path",
                &db_s,
                "--SiftMatching.use_gpu",
                "0",
                "--SiftMatching.num_threads",
                &threads,
            ];
            (stage, args_of(&common).into_iter().chain(args_of(&own)).collect())
        },
        (
            "mapper",
            args_of(&[
                "--database_path",
                &db_s,
                "--image_path",
                &images_s,
                "--output_path",
                &path_arg(&out.join("sparse")),
                "--Mapper.num_threads",
                &threads,
            ]),
        ),
    ];
    std::fs::create_dir_all(out.join("sparse")).map_err(|e| Error::io(out.join("sparse"), e))?;
    for (stage, stage_args) in &stages {
        let t = Instant::now();
        run_stage(colmap, stage, stage_args, &logs.join(format!("colmap_{stage}.log")), n, signals)?;
        times.push((stage, t.elapsed()));
        record_files(out)?;
    }
    let registered = pick_largest_model(out)?;
    let names = image_names(&images)?;
    let missing: Vec<&String> = names.iter().filter(|n| !registered.contains(n)).collect();
    let share = registered.len() as f64 / names.len() as f64;
    eprintln!(
        "registered {} of {} images ({:.0}%){}",
        registered.len(),
        names.len(),
        share * 100.0,
        if missing.is_empty() { String::new() } else { format!("; not registered: {}", list(&missing)) }
    );
    if share < 0.5 {
        return Err(Error::bad_file(
            out.join("sparse/0"),
            format!(
                "COLMAP registered {} of {} images (under half): likely blur, too few overlapping views, or \
                 textureless surfaces; see {}",
                registered.len(),
                names.len(),
                logs.display()
            ),
        ));
    }
    let t = Instant::now();
    write_transforms(colmap, out, &logs, signals)?;
    times.push(("transforms.json", t.elapsed()));
    let summary: Vec<String> = times.iter().map(|(s, d)| format!("{s} {:.1} s", d.as_secs_f64())).collect();
    eprintln!("stages: {}", summary.join(", "));
    eprintln!("dataset ready: train --data {}", out.display());
    Ok(())
}

fn args_of(a: &[&str]) -> Vec<String> {
    a.iter().map(|s| s.to_string()).collect()
}

fn path_arg(p: &Path) -> String {
    p.display().to_string()
}

fn list(names: &[&String]) -> String {
    let shown: Vec<&str> = names.iter().take(20).map(|s| s.as_str()).collect();
    let more = names.len().saturating_sub(shown.len());
    shown.join(", ") + &if more > 0 { format!(" and {more} more") } else { String::new() }
}

/// The program `name` on PATH, or one line saying how to install it.
fn tool(name: &str, install: &str) -> Result<PathBuf> {
    let path = std::env::var_os("PATH").unwrap_or_default();
    std::env::split_paths(&path)
        .map(|d| d.join(name))
        .find(|p| p.is_file())
        .ok_or_else(|| Error::config(format!("prepare needs {name}, which is not on PATH: {install}")))
}

/// The record of the files `prepare` made in --out: one path a line, relative to it.
const RECORD: &str = ".wgnerf-prepare";

/// The files under `OURS` in `out`, as paths relative to it, sorted.
fn files_under_ours(out: &Path) -> Result<Vec<String>> {
    let mut files = Vec::new();
    let mut todo: Vec<PathBuf> = OURS.iter().map(|n| out.join(n)).collect();
    while let Some(p) = todo.pop() {
        let Ok(meta) = std::fs::symlink_metadata(&p) else { continue };
        if meta.is_dir() {
            for e in std::fs::read_dir(&p).map_err(|e| Error::io(&p, e))? {
                todo.push(e.map_err(|e| Error::io(&p, e))?.path());
            }
        } else if let Ok(rel) = p.strip_prefix(out) {
            files.push(rel.to_string_lossy().into_owned());
        }
    }
    files.sort();
    Ok(files)
}

/// Records every file now under `OURS` as prepare's (--out was new, empty or prepare's, so
/// they are: frames, copies, COLMAP's model and database, logs).
fn record_files(out: &Path) -> Result<()> {
    let text: String = files_under_ours(out)?.iter().map(|f| format!("{f}\n")).collect();
    // Whole or not at all: the hook and the main thread may both write it.
    let (path, tmp) = (out.join(RECORD), out.join(format!("{RECORD}.tmp")));
    std::fs::write(&tmp, text).map_err(|e| Error::io(&tmp, e))?;
    std::fs::rename(&tmp, &path).map_err(|e| Error::io(&path, e))
}

/// Makes `out` ours: new or empty, or (with --overwrite) one `prepare` made, of which only
/// the files it recorded are removed; a file among them it did not record is refused.
fn claim_out(out: &Path, overwrite: bool) -> Result<()> {
    crate::create_out_folder(out)?;
    let empty = std::fs::read_dir(out).map_err(|e| Error::io(out, e))?.next().is_none();
    if empty {
        return Ok(());
    }
    if !out.join("prepare.json").is_file() {
        return Err(Error::bad_file(
            out,
            "--out holds files prepare did not write: give a new or empty folder",
        ));
    }
    if !overwrite {
        return Err(Error::bad_file(
            out,
            "--out holds a dataset prepare made: pass --overwrite to make it again",
        ));
    }
    let record = out.join(RECORD);
    let recorded = crate::read_list(&record, "prepare's record")?;
    let files = files_under_ours(out)?;
    let foreign: Vec<&String> = files.iter().filter(|f| !recorded.contains(*f)).collect();
    if !foreign.is_empty() {
        let why = if record.is_file() {
            "holds files prepare did not make"
        } else {
            "has no record of the files prepare made (.wgnerf-prepare: an older prepare, or a killed one)"
        };
        return Err(Error::bad_file(
            out,
            format!("{why}, which --overwrite would remove ({}): move or delete them first", list(&foreign)),
        ));
    }
    for name in OURS {
        let p = out.join(name);
        let removed = if p.is_dir() { std::fs::remove_dir_all(&p) } else { std::fs::remove_file(&p) };
        match removed {
            Err(e) if e.kind() != std::io::ErrorKind::NotFound => return Err(Error::io(&p, e)),
            _ => {}
        }
    }
    std::fs::remove_file(&record)
        .or_else(|e| if e.kind() == std::io::ErrorKind::NotFound { Ok(()) } else { Err(e) })
        .map_err(|e| Error::io(&record, e))
}

fn write_marker(out: &Path, args: &PrepareArgs) -> Result<()> {
    let marker = json!({
        "input": args.input.display().to_string(),
        "frames": args.frames,
        "max_size": args.max_size,
        "camera_model": args.camera_model,
        "wgnerf_version": env!("CARGO_PKG_VERSION"),
    });
    crate::write_json(&out.join("prepare.json"), &marker)
}

/// The image files of a folder, in name order.
fn image_files(dir: &Path) -> Result<Vec<PathBuf>> {
    let mut files: Vec<PathBuf> = std::fs::read_dir(dir)
        .map_err(|e| Error::io(dir, e))?
        .flatten()
        .map(|e| e.path())
        .filter(|p| p.is_file() && wgnerf::dataset::is_image(p))
        .collect();
    files.sort();
    Ok(files)
}

fn image_names(dir: &Path) -> Result<Vec<String>> {
    Ok(image_files(dir)?
        .iter()
        .filter_map(|p| p.file_name().map(|n| n.to_string_lossy().into_owned()))
        .collect())
}

/// Copies the folder's images into `images` (shrunk to `max_size` where larger); returns
/// their number.
fn photos_from_folder(input: &Path, images: &Path, max_size: u32, signals: &Signals) -> Result<usize> {
    let files = image_files(input)?;
    if files.is_empty() {
        let mut kinds: Vec<String> =
            wgnerf::dataset::IMAGE_EXTENSIONS.iter().map(|e| e.to_lowercase()).collect();
        kinds.sort();
        kinds.dedup();
        return Err(Error::bad_file(input, format!("holds no images ({})", kinds.join(", "))));
    }
    let bar = stage_bar(files.len() as u64, "images");
    for (i, f) in files.iter().enumerate() {
        signals.exit_if_received();
        let name = f.file_name().expect("a file").to_string_lossy().into_owned();
        let img =
            image::open(f).map_err(|e| Error::bad_file(f, format!("cannot be read as an image: {e}")))?;
        let dst = images.join(&name);
        if img.width().max(img.height()) <= max_size {
            std::fs::copy(f, &dst).map_err(|e| Error::io(&dst, e))?;
        } else {
            let small = img.resize(max_size, max_size, image::imageops::FilterType::Lanczos3);
            small.save(&dst).map_err(|e| Error::bad_file(&dst, format!("cannot be written: {e}")))?;
        }
        bar.set_position(i as u64 + 1);
    }
    bar.finish_and_clear();
    Ok(files.len())
}

/// Sharpness of a picture: the variance of its luma's Laplacian (colmap2nerf's blur score).
pub fn sharpness(img: &image::GrayImage) -> f64 {
    let (w, h) = img.dimensions();
    if w < 3 || h < 3 {
        return 0.0;
    }
    let px = |x: u32, y: u32| img.get_pixel(x, y)[0] as f64;
    let (mut sum, mut sq, mut n) = (0.0, 0.0, 0.0);
    for y in 1..h - 1 {
        for x in 1..w - 1 {
            let l = 4.0 * px(x, y) - px(x - 1, y) - px(x + 1, y) - px(x, y - 1) - px(x, y + 1);
            sum += l;
            sq += l * l;
            n += 1.0;
        }
    }
    sq / n - (sum / n).powi(2)
}

/// `frames` frames of the video: ffmpeg writes `CANDIDATES` times as many, evenly over its
/// length, and the sharpest of each window of candidates is kept.
fn frames_from_video(
    ffmpeg: &Path,
    args: &PrepareArgs,
    images: &Path,
    logs: &Path,
    signals: &Signals,
) -> Result<usize> {
    let (seconds, rate) = video_seconds(ffmpeg, &args.input, logs)?;
    // Never more candidates than the video has frames: ffmpeg would repeat them.
    let fps = (args.frames as f64 * CANDIDATES as f64 / seconds).min(rate.unwrap_or(f64::INFINITY));
    let want = (fps * seconds).ceil() as u32;
    if want < args.frames * CANDIDATES {
        eprintln!(
            "the video holds about {want} frames ({seconds:.1} s at {:.2} fps): each is a candidate",
            rate.unwrap_or(0.0)
        );
    }
    let tmp = images.with_file_name("candidates");
    std::fs::create_dir_all(&tmp).map_err(|e| Error::io(&tmp, e))?;
    let scale = format!(
        "fps={fps:.6},scale='if(gt(iw,ih),min(iw,{m}),-2)':'if(gt(iw,ih),-2,min(ih,{m}))'",
        m = args.max_size
    );
    let pattern = tmp.join("c_%05d.png");
    let stage_args = args_of(&[
        "-hide_banner",
        "-nostdin",
        "-y",
        "-i",
        &path_arg(&args.input),
        "-vf",
        &scale,
        &path_arg(&pattern),
    ]);
    run_stage(ffmpeg, "ffmpeg", &stage_args, &logs.join("ffmpeg.log"), want as usize, signals)?;
    let candidates = image_files(&tmp)?;
    if candidates.is_empty() {
        return Err(Error::bad_file(
            &args.input,
            format!("ffmpeg wrote no frames (see {})", logs.join("ffmpeg.log").display()),
        ));
    }
    let windows = (args.frames as usize).min(candidates.len());
    let bar = stage_bar(candidates.len() as u64, "sharpest frames");
    let mut kept = 0;
    for w in 0..windows {
        let (a, b) = (w * candidates.len() / windows, (w + 1) * candidates.len() / windows);
        let mut best: Option<(f64, &PathBuf)> = None;
        for c in &candidates[a..b] {
            signals.exit_if_received();
            let img = image::open(c).map_err(|e| Error::bad_file(c, format!("cannot be read: {e}")))?;
            let s = sharpness(&img.to_luma8());
            if best.is_none_or(|(bs, _)| s > bs) {
                best = Some((s, c));
            }
            bar.inc(1);
        }
        if let Some((_, c)) = best {
            let dst = images.join(format!("frame_{:05}.png", w + 1));
            std::fs::rename(c, &dst).map_err(|e| Error::io(&dst, e))?;
            kept += 1;
        }
    }
    bar.finish_and_clear();
    std::fs::remove_dir_all(&tmp).map_err(|e| Error::io(&tmp, e))?;
    Ok(kept)
}

/// The video's length in seconds, from ffmpeg's own report of the input.
/// The video's length in seconds and, where ffmpeg states it, its frame rate.
fn video_seconds(ffmpeg: &Path, input: &Path, logs: &Path) -> Result<(f64, Option<f64>)> {
    let out = Command::new(ffmpeg)
        .args(["-hide_banner", "-nostdin", "-i"])
        .arg(input)
        .output()
        .map_err(|e| Error::config(format!("cannot run ffmpeg: {e}")))?;
    let text = String::from_utf8_lossy(&out.stderr);
    std::fs::write(logs.join("ffprobe.log"), text.as_bytes()).map_err(|e| Error::io(logs, e))?;
    let duration = text.lines().find_map(|l| l.trim().strip_prefix("Duration: ")).and_then(|d| {
        let hms = d.split(',').next()?;
        let mut parts = hms.split(':').map(|p| p.parse::<f64>());
        let (h, m, s) = (parts.next()?.ok()?, parts.next()?.ok()?, parts.next()?.ok()?);
        Some(h * 3600.0 + m * 60.0 + s)
    });
    // "Stream #0:0: Video: h264 ..., 1280x720, 30 fps, 30 tbr, ...".
    let rate = text
        .lines()
        .filter(|l| l.contains("Video:"))
        .find_map(|l| l.split(", ").find_map(|f| f.strip_suffix(" fps")?.trim().parse::<f64>().ok()))
        .filter(|r| r.is_finite() && *r > 0.0);
    match duration {
        Some(d) if d.is_finite() && d > 0.0 => Ok((d, rate)),
        _ => Err(Error::bad_file(input, "ffmpeg finds no video with a duration in it")),
    }
}

fn stage_bar(len: u64, what: &str) -> indicatif::ProgressBar {
    let bar = crate::progress_bar(len, &format!("{{elapsed_precise}} [{{bar:30}}] {{pos}}/{{len}} {what}"));
    if !std::io::stderr().is_terminal() {
        bar.set_draw_target(indicatif::ProgressDrawTarget::hidden());
    }
    bar
}

/// Runs `program args` with its output in `log`, showing its progress: the `[i/N]` counts
/// COLMAP and the `frame=` counts ffmpeg print, out of `expected` where they give none. A
/// signal stops the stage (and the child) at once; a failure names the log.
fn run_stage(
    program: &Path,
    stage: &str,
    args: &[String],
    log: &Path,
    expected: usize,
    signals: &Signals,
) -> Result<()> {
    let file = std::fs::File::create(log).map_err(|e| Error::io(log, e))?;
    let err = file.try_clone().map_err(|e| Error::io(log, e))?;
    let mut command = Command::new(program);
    if program.ends_with("colmap") {
        command.arg(stage);
    }
    let mut child: Child = command
        .args(args)
        .env("QT_QPA_PLATFORM", "offscreen")
        .stdin(Stdio::null())
        .stdout(file)
        .stderr(err)
        .spawn()
        .map_err(|e| Error::config(format!("cannot run {}: {e}", program.display())))?;
    let terminal = std::io::stderr().is_terminal();
    let bar = stage_bar(expected as u64, stage);
    let start = Instant::now();
    let mut last_line = Instant::now();
    let status = loop {
        if let Some(sig) = signals.received() {
            let _ = child.kill();
            let _ = child.wait();
            eprintln!("signal {sig}: {stage} stopped; the dataset folder is unfinished");
            signals.exit(sig);
        }
        if let Some(status) = child.try_wait().map_err(|e| Error::config(format!("{stage}: {e}")))? {
            break status;
        }
        let (done, total) = progress_in(log);
        if let Some(total) = total {
            bar.set_length(total as u64);
        }
        bar.set_position(done as u64);
        // Without a terminal, a line every 10 s.
        if !terminal && last_line.elapsed() >= Duration::from_secs(10) {
            last_line = Instant::now();
            eprintln!(
                "{stage}: {done}/{} after {:.0} s",
                total.unwrap_or(expected),
                start.elapsed().as_secs_f64()
            );
        }
        std::thread::sleep(Duration::from_millis(200));
    };
    bar.finish_and_clear();
    if !status.success() {
        // The log's last words are usually the reason.
        let bytes = wgnerf::io::read_regular(log, wgnerf::io::MAX_BINARY, "log").unwrap_or_default();
        let text = String::from_utf8_lossy(&bytes[bytes.len().saturating_sub(4096)..]);
        let last = text.lines().rev().map(str::trim).find(|l| !l.is_empty()).unwrap_or("(the log is empty)");
        let last: String = last.chars().take(200).collect();
        return Err(Error::bad_file(log, format!("{stage} failed ({status}); the log ends: {last}")));
    }
    eprintln!("{stage}: done in {:.1} s (log: {})", start.elapsed().as_secs_f64(), log.display());
    Ok(())
}

/// The last progress count in a log: COLMAP's `[i/N]` (done, Some(N)), the mapper's
/// registered images or ffmpeg's `frame= i` (done, None).
fn progress_in(log: &Path) -> (usize, Option<usize>) {
    let Ok(file) = std::fs::File::open(log) else { return (0, None) };
    let mut last = (0, None);
    for line in std::io::BufReader::new(file).lines().map_while(|l| l.ok()) {
        for part in line.split(['\r']) {
            if let Some(open) = part.rfind('[') {
                let inner = &part[open + 1..];
                if let Some((i, rest)) = inner.split_once('/') {
                    let n: String = rest.chars().take_while(|c| c.is_ascii_digit()).collect();
                    if let (Ok(i), Ok(n)) = (i.trim().parse::<usize>(), n.parse::<usize>()) {
                        last = (i, Some(n));
                    }
                }
            }
            // The mapper: "Registering image #12 (7)", the 7th image it registered.
            if let Some(rest) = part.trim_start().strip_prefix("Registering image #") {
                let k: Option<usize> =
                    rest.split_once('(').and_then(|(_, k)| k.trim_end_matches(')').trim().parse().ok());
                if let Some(k) = k {
                    last = (k, None);
                }
            }
            if let Some(f) = part.find("frame=") {
                let digits: String =
                    part[f + 6..].trim_start().chars().take_while(|c| c.is_ascii_digit()).collect();
                if let Ok(i) = digits.parse() {
                    last = (i, None);
                }
            }
        }
    }
    last
}

/// The registered images of the model with the most of them, made `sparse/0` (COLMAP numbers
/// its models in the order it built them); every model is reported.
fn pick_largest_model(out: &Path) -> Result<Vec<String>> {
    let sparse = out.join("sparse");
    let mut models: Vec<(PathBuf, Vec<String>)> = Vec::new();
    for e in std::fs::read_dir(&sparse).map_err(|e| Error::io(&sparse, e))?.flatten() {
        let p = e.path();
        if p.join("images.bin").is_file() {
            let names = registered_names(&p.join("images.bin"))?;
            models.push((p, names));
        }
    }
    if models.is_empty() {
        return Err(Error::bad_file(
            &sparse,
            "COLMAP's mapper made no model: the images did not match (blur, too little overlap, textureless \
             surfaces); see logs/colmap_mapper.log",
        ));
    }
    models.sort_by_key(|m| std::cmp::Reverse(m.1.len()));
    if models.len() > 1 {
        let sizes: Vec<String> = models
            .iter()
            .map(|(p, n)| {
                format!("{} ({} images)", p.file_name().unwrap_or_default().to_string_lossy(), n.len())
            })
            .collect();
        eprintln!("COLMAP made {} models: {}; taking the largest", models.len(), sizes.join(", "));
    }
    let best = &models[0].0;
    let zero = sparse.join("0");
    if *best != zero {
        let swap = sparse.join("swap");
        std::fs::rename(&zero, &swap).map_err(|e| Error::io(&zero, e))?;
        std::fs::rename(best, &zero).map_err(|e| Error::io(best, e))?;
        std::fs::rename(&swap, best).map_err(|e| Error::io(best, e))?;
    }
    Ok(models.swap_remove(0).1)
}

/// The image names of a COLMAP `images.bin` (its counts checked against the bytes left).
fn registered_names(file: &Path) -> Result<Vec<String>> {
    let bytes = wgnerf::io::read_regular(file, wgnerf::io::MAX_BINARY, "COLMAP images.bin")?;
    let bad = || Error::bad_file(file, "is not a COLMAP images.bin (truncated or corrupt)");
    let mut at = 0usize;
    let mut take = |n: usize| -> Result<&[u8]> {
        let s = bytes.get(at..at + n).ok_or_else(bad)?;
        at += n;
        Ok(s)
    };
    let u64_of = |s: &[u8]| u64::from_le_bytes(s.try_into().expect("8 bytes"));
    let count = u64_of(take(8)?);
    let mut names = Vec::new();
    for _ in 0..count {
        take(4 + 7 * 8 + 4)?;
        let mut name = Vec::new();
        loop {
            let b = take(1)?[0];
            if b == 0 {
                break;
            }
            name.push(b);
        }
        names.push(String::from_utf8_lossy(&name).into_owned());
        let points = u64_of(take(8)?) as usize;
        take(points.checked_mul(24).ok_or_else(bad)?)?;
    }
    Ok(names)
}

/// `transforms.json` (nerfstudio's layout: one OPENCV-style camera, camera-to-world poses in
/// OpenGL axes, COLMAP's world) from the text export of `sparse/0`.
fn write_transforms(colmap: &Path, out: &Path, logs: &Path, signals: &Signals) -> Result<()> {
    let text = out.join("logs/model_text");
    std::fs::create_dir_all(&text).map_err(|e| Error::io(&text, e))?;
    let args = args_of(&[
        "--input_path",
        &path_arg(&out.join("sparse/0")),
        "--output_path",
        &path_arg(&text),
        "--output_type",
        "TXT",
    ]);
    run_stage(colmap, "model_converter", &args, &logs.join("colmap_model_converter.log"), 1, signals)?;
    // images.txt lists every keypoint of every image: hundreds of KiB an image.
    let read =
        |name: &str| wgnerf::io::read_regular_to_string(&text.join(name), wgnerf::io::MAX_BINARY, name);
    let doc = transforms_of(&text, &read("cameras.txt")?, &read("images.txt")?)?;
    crate::write_json(&out.join("transforms.json"), &doc)
}

/// The `transforms.json` document of COLMAP's text export in `text` (its `cameras.txt` and
/// `images.txt`, passed in as `cameras` and `images`).
fn transforms_of(text: &Path, cameras: &str, images: &str) -> Result<Value> {
    let data = |s: &str| {
        s.lines()
            .filter(|l| !l.starts_with('#') && !l.trim().is_empty())
            .map(str::to_owned)
            .collect::<Vec<_>>()
    };
    let (cameras_txt, images_txt) = (text.join("cameras.txt"), text.join("images.txt"));
    let cameras = data(cameras);
    let cam: Vec<&str> = cameras
        .first()
        .ok_or_else(|| Error::bad_file(&cameras_txt, "no camera"))?
        .split_whitespace()
        .collect();
    let num = |file: &Path, s: &str| {
        s.parse::<f64>()
            .ok()
            .filter(|v| v.is_finite())
            .ok_or_else(|| Error::bad_file(file, format!("bad number {s}")))
    };
    let short = |what: &str| Error::bad_file(&cameras_txt, format!("the first camera has too few {what}"));
    if cam.len() < 4 {
        return Err(short("fields"));
    }
    let (model, w, h) = (cam[1], num(&cameras_txt, cam[2])?, num(&cameras_txt, cam[3])?);
    let p: Vec<f64> = cam[4..].iter().map(|s| num(&cameras_txt, s)).collect::<Result<_>>()?;
    let mut doc = json!({"w": w, "h": h, "camera_model": "OPENCV"});
    let (f, rest) = match (model, p.as_slice()) {
        ("SIMPLE_PINHOLE" | "SIMPLE_RADIAL", [f, cx, cy, rest @ ..]) => ([*f, *f, *cx, *cy], rest),
        (_, [fx, fy, cx, cy, rest @ ..]) if !model.starts_with("SIMPLE") => ([*fx, *fy, *cx, *cy], rest),
        _ => return Err(short(&format!("parameters for {model}"))),
    };
    for (k, v) in ["fl_x", "fl_y", "cx", "cy"].iter().zip(f) {
        doc[*k] = json!(v);
    }
    for (k, v) in ["k1", "k2", "p1", "p2"].iter().zip(rest) {
        doc[*k] = json!(v);
    }
    let mut frames = Vec::new();
    // images.txt: a pose line, then a line of 2D points (a multiple of three values), per image.
    for line in data(images).iter().filter(|l| l.split_whitespace().count() == 10) {
        let t: Vec<&str> = line.split_whitespace().collect();
        let v: Vec<f64> = t[1..8].iter().map(|s| num(&images_txt, s)).collect::<Result<_>>()?;
        let q = wgnerf::glam::DQuat::from_xyzw(v[1], v[2], v[3], v[0]).normalize();
        let w2c =
            wgnerf::glam::DAffine3::from_rotation_translation(q, wgnerf::glam::DVec3::new(v[4], v[5], v[6]));
        let c2w = wgnerf::glam::DMat4::from(w2c.inverse());
        // OpenCV camera axes to OpenGL's: y and z flipped.
        let gl = c2w * wgnerf::glam::DMat4::from_diagonal(wgnerf::glam::DVec4::new(1.0, -1.0, -1.0, 1.0));
        let rows: Vec<Vec<f64>> = (0..4).map(|r| (0..4).map(|c| gl.col(c)[r]).collect()).collect();
        frames.push(json!({"file_path": format!("images/{}", t[9]), "transform_matrix": rows}));
    }
    // The COLMAP model these poses come from: the loader reads that model, not this copy.
    doc["colmap_model"] = json!("sparse/0");
    doc["frames"] = json!(frames);
    Ok(doc)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// COLMAP's text export to transforms.json: intrinsics by model, poses in OpenGL axes;
    /// short or non-numeric camera lines are one-line errors.
    #[test]
    fn transforms_come_from_the_text_export_and_refuse_short_cameras() {
        let dir = Path::new("model_text");
        let images = "# header\n1 1 0 0 0 0.5 -1 2 1 a.png\n10.0 20.0 -1 11.0 21.0 3\n";
        let doc = transforms_of(dir, "1 PINHOLE 640 480 500 510 320 240\n", images).unwrap();
        assert_eq!([&doc["fl_x"], &doc["fl_y"], &doc["cx"], &doc["cy"]], [500.0, 510.0, 320.0, 240.0]);
        let frames = doc["frames"].as_array().unwrap();
        assert_eq!(frames.len(), 1);
        assert_eq!(frames[0]["file_path"], "images/a.png");
        // The identity rotation: the centre is -t; OpenGL's y and z axes point the other way.
        let rows = &frames[0]["transform_matrix"];
        assert_eq!(rows[0], json!([1.0, 0.0, 0.0, -0.5]));
        assert_eq!(rows[1], json!([0.0, -1.0, 0.0, 1.0]));
        assert_eq!(rows[2], json!([0.0, 0.0, -1.0, -2.0]));
        let simple = transforms_of(dir, "1 SIMPLE_RADIAL 640 480 500 320 240 0.1\n", images).unwrap();
        assert_eq!([&simple["fl_x"], &simple["fl_y"], &simple["k1"]], [500.0, 500.0, 0.1]);
        for (cameras, says) in [
            ("1 PINHOLE 640\n", "too few fields"),
            ("1 PINHOLE 640 480 500 510 320\n", "too few parameters for PINHOLE"),
            ("1 SIMPLE_PINHOLE 640 480 500 320\n", "too few parameters for SIMPLE_PINHOLE"),
            ("1 PINHOLE 640 480 500 nan 320 240\n", "bad number nan"),
            ("# nothing\n", "no camera"),
        ] {
            let e = transforms_of(dir, cameras, images).unwrap_err().to_string();
            assert!(e.contains(says) && e.contains("cameras.txt") && !e.contains('\n'), "{cameras:?}: {e}");
        }
    }

    #[test]
    fn a_blurred_picture_is_less_sharp() {
        let sharp = image::GrayImage::from_fn(64, 48, |x, y| {
            image::Luma([if (x / 3 + y / 3) % 2 == 0 { 30 } else { 220 }])
        });
        let blurred = image::imageops::blur(&sharp, 2.0);
        let (s, b) = (sharpness(&sharp), sharpness(&blurred));
        assert!(s > 4.0 * b && b > 0.0, "sharp {s}, blurred {b}");
    }

    #[test]
    fn progress_counts_come_from_the_logs() {
        let d = std::env::temp_dir().join(format!("wgnerf-progress-{}", std::process::id()));
        std::fs::create_dir_all(&d).unwrap();
        for (text, want) in [
            ("Processed file [1/32]\nProcessed file [7/32]\n", (7, Some(32))),
            ("Elapsed time: 0.3 [minutes]\nRegistering image #12 (5)\n", (5, None)),
            ("frame=   10 fps=0.0\rframe=   42 fps=9\r", (42, None)),
        ] {
            let f = d.join("log");
            std::fs::write(&f, text).unwrap();
            assert_eq!(progress_in(&f), want, "{text}");
        }
        std::fs::remove_dir_all(&d).unwrap();
    }
}
