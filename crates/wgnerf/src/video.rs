//! Videos from numbered frames: GIF through the `image` crate's encoder, MP4 through an
//! `ffmpeg` found on PATH (wgnerf ships no video codec of its own).

use std::path::{Path, PathBuf};
use std::process::Command;

use crate::error::{Error, Result};

/// A video container wgnerf writes.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum VideoFormat {
    /// Animated GIF (no external tool needed).
    Gif,
    /// H.264 MP4 through `ffmpeg`.
    Mp4,
}

impl VideoFormat {
    /// The format a file name asks for by its extension.
    pub fn of(path: &Path) -> Result<Self> {
        match path.extension().and_then(|e| e.to_str()).map(str::to_ascii_lowercase).as_deref() {
            Some("gif") => Ok(VideoFormat::Gif),
            Some("mp4") => Ok(VideoFormat::Mp4),
            _ => Err(Error::bad_file(path, "a video is written as .gif or .mp4")),
        }
    }
}

/// The name of frame `i`: `frame_0000.png`, ... (the pattern ffmpeg reads as `frame_%04d.png`).
pub fn frame_name(i: usize) -> String {
    format!("frame_{i:04}")
}

/// Whether `ffmpeg` runs from PATH.
pub fn ffmpeg_available() -> bool {
    Command::new("ffmpeg").arg("-version").output().is_ok_and(|o| o.status.success())
}

/// Writes the PNG `frames` (one size) as a looping GIF at `fps` frames per second, reading
/// them one at a time.
pub fn write_gif(path: &Path, frames: &[PathBuf], fps: u32) -> Result<()> {
    use image::codecs::gif::{GifEncoder, Repeat};
    if fps == 0 {
        return Err(Error::config("a video needs at least 1 frame per second"));
    }
    let file = std::fs::File::create(path).map_err(|e| Error::io(path, e))?;
    let mut encoder = GifEncoder::new_with_speed(std::io::BufWriter::new(file), 10);
    let gif_error = |e: image::ImageError| Error::bad_file(path, format!("cannot write GIF: {e}"));
    encoder.set_repeat(Repeat::Infinite).map_err(gif_error)?;
    let mut size = None;
    for f in frames {
        let img =
            image::open(f).map_err(|e| Error::bad_file(f, format!("cannot read frame: {e}")))?.to_rgba8();
        if *size.get_or_insert(img.dimensions()) != img.dimensions() {
            return Err(Error::bad_file(f, "frames of a video need one size"));
        }
        let delay = image::Delay::from_numer_denom_ms(1000, fps);
        encoder.encode_frame(image::Frame::from_parts(img, 0, 0, delay)).map_err(gif_error)?;
    }
    Ok(())
}

/// Writes `dir/frame_%04d.png` (numbered from 0) as H.264 MP4 at `fps` with `ffmpeg`; sides
/// padded to even sizes, as yuv420p needs.
pub fn write_mp4(path: &Path, dir: &Path, frames: usize, fps: u32) -> Result<()> {
    if fps == 0 {
        return Err(Error::config("a video needs at least 1 frame per second"));
    }
    let out = Command::new("ffmpeg")
        .args(["-loglevel", "error", "-y", "-framerate", &fps.to_string(), "-i"])
        .arg(dir.join("frame_%04d.png"))
        // Exactly this render's frames: a longer earlier render's may follow them in `dir`.
        .args(["-frames:v", &frames.to_string()])
        .args(["-vf", "pad=ceil(iw/2)*2:ceil(ih/2)*2", "-pix_fmt", "yuv420p", "-c:v", "libx264"])
        .arg(path)
        .output()
        .map_err(|e| Error::bad_file(path, format!("cannot run ffmpeg: {e}")))?;
    if !out.status.success() {
        let err = String::from_utf8_lossy(&out.stderr);
        let last = err.lines().last().unwrap_or("no message");
        return Err(Error::bad_file(path, format!("ffmpeg failed: {last}")));
    }
    Ok(())
}
