//! The command-line tools as library functions (the binaries only parse arguments and map
//! errors to exit codes), plus what they share: adapter and data arguments, the run folder,
//! progress bars.

pub mod bench;
pub mod export;
pub mod plot;
pub mod prepare;
pub mod render;
pub mod run_folder;
pub mod signals;
pub mod train;
#[cfg(feature = "view")]
pub mod view;

use std::io::IsTerminal;
use std::path::PathBuf;
use std::process::ExitCode;
use std::sync::Arc;

use clap::Args;
use wgnerf::dataset::{self, Dataset, Format};
use wgnerf::gpu::{list_adapters, Backend, GpuContext};
use wgnerf::{Error, Result};

#[derive(Args, Debug, Clone, Default)]
pub struct GpuArgs {
    /// Use the adapter whose name contains NAME (case-insensitive).
    #[arg(long, value_name = "NAME", env = "WGNERF_ADAPTER", help_heading = "Device")]
    pub adapter: Option<String>,
    /// Print the adapters wgpu sees, in order of preference, and exit.
    #[arg(long, help_heading = "Device")]
    pub list_adapters: bool,
    /// The graphics API to open the adapter through: vulkan, gl, metal or dx12 [vulkan, metal
    /// or dx12, whichever the system has; gl only when named: a way out where the Vulkan
    /// driver misbehaves].
    #[arg(long, help_heading = "Device", value_parser = |s: &str| s.parse::<Backend>())]
    pub backend: Option<Backend>,
    /// Force the fused MLPs' kernels, tiled or lanes (for side-by-side benchmarks) [lanes on
    /// a CPU rasterizer where they fit, else tiled].
    #[arg(long, hide = true, env = "WGNERF_MLP", value_parser = ["tiled", "lanes"])]
    pub mlp: Option<String>,
    /// Bind uniforms as storage buffers, 1 or 0 [1 on lavapipe, whose uniforms leak memory].
    #[arg(long, hide = true, env = "WGNERF_UNIFORMS_AS_STORAGE", value_parser = clap::builder::BoolishValueParser::new())]
    pub uniforms_as_storage: Option<bool>,
}

impl GpuArgs {
    /// Prints the adapter list when asked (returns true: the caller exits).
    pub fn handle_list(&self) -> bool {
        if self.list_adapters {
            let adapters = list_adapters(self.backend);
            if adapters.is_empty() {
                println!("no adapters found");
            }
            for (i, a) in adapters.iter().enumerate() {
                println!("{i}: {a}");
            }
            println!("(first is the default; choose with --adapter NAME or WGNERF_ADAPTER=NAME)");
        }
        self.list_adapters
    }

    pub fn open(&self) -> Result<Arc<GpuContext>> {
        let mut ctx = GpuContext::open(self.adapter.as_deref(), self.backend)?;
        ctx.mlp_lanes = self.mlp.as_deref().map(|m| m == "lanes");
        if let Some(on) = self.uniforms_as_storage {
            ctx.uniforms_as_storage = on;
        }
        eprintln!("adapter: {}", ctx.adapter);
        Ok(Arc::new(ctx))
    }
}

#[derive(Args, Debug, Clone, Default)]
pub struct DataArgs {
    /// Dataset folder (NSVF, Blender, transforms.json or COLMAP layout); without it, the
    /// built-in procedural scene.
    #[arg(long, value_name = "DIR", help_heading = "Data")]
    pub data: Option<PathBuf>,
    /// Force the dataset layout instead of detecting it.
    #[arg(long, help_heading = "Data", value_parser = clap::builder::PossibleValuesParser::new(wgnerf::dataset::Format::ALL.map(wgnerf::dataset::Format::name)))]
    pub format: Option<String>,
}

/// Where a run's data came from, as recorded in its config.json.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct DataSource {
    /// A dataset folder, or None for the built-in scene.
    pub path: Option<PathBuf>,
    pub format: Option<Format>,
    /// Every Nth view held out as val where the data has no split of its own
    /// (`LoadOptions::holdout_every`); config.json files from before the flag read as the
    /// loader's default.
    #[serde(default = "default_holdout_every")]
    pub holdout_every: u32,
    /// Each view shrunk this many times a side (`LoadOptions::downscale`); config.json files
    /// from before the flag read as 1.
    #[serde(default = "default_downscale")]
    pub downscale: u32,
}

fn default_holdout_every() -> u32 {
    dataset::LoadOptions::default().holdout_every
}

fn default_downscale() -> u32 {
    dataset::LoadOptions::default().downscale
}

impl DataArgs {
    pub fn source(&self) -> Result<DataSource> {
        let format = self.format.as_deref().map(str::parse).transpose()?;
        Ok(DataSource::new(self.data.clone(), format))
    }
}

impl DataSource {
    /// A source with the loader's default options.
    pub fn new(path: Option<PathBuf>, format: Option<Format>) -> Self {
        DataSource { path, format, holdout_every: default_holdout_every(), downscale: default_downscale() }
    }

    /// The dataset as recorded (its `downscale`).
    pub fn load(&self) -> Result<Dataset> {
        self.load_within(None)
    }

    /// The dataset, shrunk further where its training images would not fit `fit`
    /// (`LoadOptions::fit`; the result's `downscale` says how far).
    pub fn load_within(&self, fit: Option<dataset::ImageBudget>) -> Result<Dataset> {
        match &self.path {
            Some(p) => {
                eprintln!("loading {}", p.display());
                let bar = progress_bar(0, "{elapsed_precise} [{bar:30}] {pos}/{len} images decoded");
                if !std::io::stderr().is_terminal() {
                    bar.set_draw_target(indicatif::ProgressDrawTarget::hidden());
                }
                let shown = bar.clone();
                let mut opts = dataset::LoadOptions::default();
                opts.holdout_every = self.holdout_every;
                opts.downscale = self.downscale;
                opts.fit = fit;
                opts.progress = Some(wgnerf::LoadProgress(Arc::new(move |done, listed| {
                    shown.set_length(listed as u64);
                    shown.set_position(done as u64);
                })));
                let start = std::time::Instant::now();
                let loaded = dataset::load_with(p, self.format, &opts);
                bar.finish_and_clear();
                if bar.length().is_some_and(|n| n > 0) {
                    eprintln!("{} images decoded in {:.1} s", bar.position(), start.elapsed().as_secs_f64());
                }
                loaded
            }
            None => {
                eprintln!("using the built-in scene");
                Ok(wgnerf::scene::builtin(Default::default()))
            }
        }
    }

    pub fn is_builtin(&self) -> bool {
        self.path.is_none()
    }
}

/// The process's arguments, parsed as `T` by [`matches`].
pub fn parse<T: clap::Parser>() -> T {
    T::from_arg_matches(&matches(T::command())).unwrap_or_else(|e| bad_flags(e))
}

/// The process's arguments, matched against `cmd`. Every command takes negative numbers as
/// values, so that `--lr -1` reaches the check that names the flag and its range. A bad flag
/// exits with 2, clap's message on one line; --help and --version print as clap's do.
pub fn matches(cmd: clap::Command) -> clap::ArgMatches {
    fn negatives(cmd: clap::Command) -> clap::Command {
        cmd.allow_negative_numbers(true).mut_subcommands(negatives)
    }
    negatives(cmd).try_get_matches().unwrap_or_else(|e| bad_flags(e))
}

fn bad_flags(e: clap::Error) -> ! {
    // Help, the version, and the help a bare `wgnerf` prints, as clap prints them.
    if !e.use_stderr() || e.kind() == clap::error::ErrorKind::DisplayHelpOnMissingArgumentOrSubcommand {
        e.exit()
    }
    eprintln!("{}", clap_line(&e.render().to_string()));
    std::process::exit(e.exit_code())
}

/// clap's error message on one line: its usage and --help hint, which say nothing about the
/// flag at fault, become one hint.
fn clap_line(rendered: &str) -> String {
    let mut line = String::new();
    let parts = rendered
        .lines()
        .map(str::trim)
        .filter(|l| !l.is_empty() && !l.starts_with("Usage:") && !l.starts_with("For more information"));
    for part in parts {
        // A list's items follow its colon; separate messages take a semicolon.
        let sep = if line.is_empty() {
            ""
        } else if line.ends_with(':') {
            " "
        } else {
            "; "
        };
        line = format!("{line}{sep}{part}");
    }
    one_line(&format!("{line} (see --help)"))
}

/// Runs a tool's body: errors print as one line and exit with 1.
pub fn exit(result: Result<()>) -> ExitCode {
    exit_with(result.map(|()| ExitCode::SUCCESS))
}

/// An error as the tools say it: a library setting by the flag that sets it (`grid.levels`
/// is `--hash-levels`; render's options are its flags of the same names).
pub fn as_flags(e: Error) -> String {
    match e {
        Error::Setting { setting, problem } => {
            let at = format!("/model/{}", setting.replace('.', "/"));
            let flag = train::setting_at(&at).unwrap_or(&setting).replace('_', "-");
            format!("--{flag} {problem}")
        }
        e @ Error::Diverged { .. } => format!("{e} (the run's last checkpoint before it is kept)"),
        e => e.to_string(),
    }
}

/// As [`exit`], for a body that chooses its exit code.
pub fn exit_with(result: Result<ExitCode>) -> ExitCode {
    match result {
        Ok(code) => code,
        Err(e) => {
            eprintln!("error: {}", one_line(&as_flags(e)));
            ExitCode::FAILURE
        }
    }
}

/// The most characters of an error line: parsers quote whole values and snippets.
const MAX_ERROR: usize = 400;

/// `message` on one line (parsers' multi-line snippets folded) of at most `MAX_ERROR`
/// characters.
pub fn one_line(message: &str) -> String {
    clip(&message.split_whitespace().collect::<Vec<_>>().join(" "), MAX_ERROR)
}

/// At most `max` characters of `s`, marked where cut.
pub fn clip(s: &str, max: usize) -> String {
    match s.char_indices().nth(max) {
        Some((i, _)) => format!("{}... (cut)", &s[..i]),
        None => s.to_string(),
    }
}

/// A crop box from `XMIN,YMIN,ZMIN,XMAX,YMAX,ZMAX` (world coordinates): six finite numbers,
/// each low below its high.
pub(crate) fn parse_crop(s: &str) -> std::result::Result<wgnerf::dataset::Aabb, String> {
    let v: Vec<f64> = s
        .split(',')
        .map(|p| p.trim().parse::<f64>())
        .collect::<std::result::Result<_, _>>()
        .map_err(|_| format!("'{s}' is not six comma-separated numbers XMIN,YMIN,ZMIN,XMAX,YMAX,ZMAX"))?;
    if v.len() != 6 || !v.iter().all(|x| x.is_finite()) {
        return Err(format!("'{s}' is not six finite numbers XMIN,YMIN,ZMIN,XMAX,YMAX,ZMAX"));
    }
    let (lo, hi) = ([v[0], v[1], v[2]], [v[3], v[4], v[5]]);
    if let Some(a) = (0..3).find(|&a| lo[a] >= hi[a]) {
        return Err(format!("'{s}': the box's {} range {} to {} is empty", ["x", "y", "z"][a], lo[a], hi[a]));
    }
    Ok(wgnerf::dataset::Aabb { lo, hi })
}

/// Creates the `--out` folder `dir` where it is missing; refuses a file there.
pub(crate) fn create_out_folder(dir: &std::path::Path) -> Result<()> {
    if dir.exists() && !dir.is_dir() {
        return Err(Error::bad_file(dir, "--out is a file, not a folder"));
    }
    std::fs::create_dir_all(dir).map_err(|e| Error::io(dir, e))
}

/// Runs a tool whose output folder is `dir` (with `signals`, installed first): where `dir`
/// is new and the tool leaves nothing in it but its bookkeeping files `own` (a start that
/// failed or was stopped, here or by a signal's exit), it is removed again with the parent
/// folders made for it, so that nothing is left behind.
pub(crate) fn in_out_folder<T>(
    dir: &std::path::Path,
    own: &'static [&'static str],
    signals: &signals::Signals,
    tool: impl FnOnce() -> Result<T>,
) -> Result<T> {
    let Some(new) = NewFolder::before_creating(dir) else { return tool() };
    let on_exit = new.clone();
    signals.before_exit(move || on_exit.remove_if_unused(own));
    let result = tool();
    new.remove_if_unused(own);
    result
}

/// An output folder that did not exist, and the first of its parents that did not either.
#[derive(Clone)]
struct NewFolder {
    dir: std::path::PathBuf,
    top: std::path::PathBuf,
}

impl NewFolder {
    /// None where `dir` exists.
    fn before_creating(dir: &std::path::Path) -> Option<NewFolder> {
        let missing =
            |p: &std::path::Path| !p.as_os_str().is_empty() && std::fs::symlink_metadata(p).is_err();
        if !missing(dir) {
            return None;
        }
        let mut top = dir.to_path_buf();
        while let Some(parent) = top.parent().filter(|p| missing(p)) {
            top = parent.to_path_buf();
        }
        Some(NewFolder { dir: dir.to_path_buf(), top })
    }

    /// Removes the folder, its files `own` and the parents made for it, where it holds
    /// nothing else.
    fn remove_if_unused(&self, own: &[&str]) {
        let Ok(entries) = std::fs::read_dir(&self.dir) else { return };
        let names: Vec<std::ffi::OsString> = entries.flatten().map(|e| e.file_name()).collect();
        if !names.iter().all(|n| own.iter().any(|o| n == o)) {
            return;
        }
        for n in names {
            let _ = std::fs::remove_file(self.dir.join(n));
        }
        // Each fails, as it should, on a folder with anything else in it.
        let mut dir = self.dir.as_path();
        while std::fs::remove_dir(dir).is_ok() && dir != self.top {
            let Some(parent) = dir.parent() else { return };
            dir = parent;
        }
    }
}

/// Refuses a symbolic link at `path`, which `writer` would write through, out of its folder.
pub(crate) fn refuse_link(path: &std::path::Path, writer: &str) -> Result<()> {
    if std::fs::symlink_metadata(path).is_ok_and(|m| m.file_type().is_symlink()) {
        return Err(Error::bad_file(
            path,
            format!("is a symbolic link: {writer} writes only its own files, not through links"),
        ));
    }
    Ok(())
}

/// The lines of a list file wgnerf keeps (a manifest, a record), or none where it does not
/// exist yet.
pub(crate) fn read_list(path: &std::path::Path, what: &str) -> Result<std::collections::HashSet<String>> {
    if !path.exists() {
        return Ok(Default::default());
    }
    let text = wgnerf::io::read_regular_to_string(path, wgnerf::io::MAX_TEXT, what)?;
    Ok(text.lines().map(String::from).collect())
}

/// Writes `value` to `path` whole or not at all: into a new temporary file beside it (one of
/// this process's name, never a file that exists), renamed over `path`.
pub(crate) fn write_json(path: &std::path::Path, value: &impl serde::Serialize) -> Result<()> {
    use std::io::Write;
    let text = serde_json::to_string_pretty(value).map_err(|e| Error::config(format!("JSON: {e}")))? + "\n";
    let name = path.file_name().map(|n| n.to_string_lossy()).unwrap_or_default();
    let tmp = path.with_file_name(format!(".{name}.{}.tmp", std::process::id()));
    let mut file = std::fs::File::create_new(&tmp).map_err(|e| Error::io(&tmp, e))?;
    let written = file.write_all(text.as_bytes()).map_err(|e| Error::io(&tmp, e));
    drop(file);
    written.and_then(|()| std::fs::rename(&tmp, path).map_err(|e| Error::io(path, e))).inspect_err(|_| {
        let _ = std::fs::remove_file(&tmp);
    })
}

pub(crate) fn progress_bar(len: u64, template: &str) -> indicatif::ProgressBar {
    let bar = indicatif::ProgressBar::new(len);
    let style = indicatif::ProgressStyle::with_template(template)
        .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar())
        .progress_chars("=> ");
    bar.set_style(style);
    bar
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn json_is_written_whole_and_never_through_a_file_of_the_temporary_name() {
        let dir = std::env::temp_dir().join(format!("wgnerf-write-json-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("report.json");
        std::fs::write(&path, "old").unwrap();
        write_json(&path, &serde_json::json!({"a": 1})).unwrap();
        assert_eq!(std::fs::read_to_string(&path).unwrap(), "{\n  \"a\": 1\n}\n");
        let names = |d: &std::path::Path| std::fs::read_dir(d).unwrap().count();
        assert_eq!(names(&dir), 1, "the temporary file is gone");
        // A file of the temporary's name is someone's: it is kept, and the write refused.
        let theirs = dir.join(format!(".report.json.{}.tmp", std::process::id()));
        std::fs::write(&theirs, "mine").unwrap();
        let e = write_json(&path, &serde_json::json!({"a": 2})).unwrap_err().to_string();
        assert!(e.contains(".report.json."), "{e}");
        assert_eq!(std::fs::read_to_string(&theirs).unwrap(), "mine");
        assert!(std::fs::read_to_string(&path).unwrap().contains("\"a\": 1"));
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
