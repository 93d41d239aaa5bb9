//! The run folder `train` writes: config.json, log.jsonl, the checkpoint, evaluation
//! pictures, psnr.png and summary.json, plus `.wgnerf-run` (the names of the files the run
//! wrote, so that nothing else in the folder is ever deleted or overwritten) and, while a
//! `train` works on it, `train.lock` (its process id).

use std::io::Write;
use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};
use wgnerf::checkpoint;
use wgnerf::io::{read_regular_to_string, MAX_TEXT};
use wgnerf::models::ModelConfig;
use wgnerf::Checkpoint;
use wgnerf::{picture, Error, Result};

use crate::DataSource;

/// What config.json holds: enough to resume the run or render from it.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct RunConfig {
    pub data: DataSource,
    /// The model and its whole configuration (`"model": "ngp"` or `"seed"` inside).
    pub model: ModelConfig,
    pub schedule: RunSchedule,
    pub wgnerf_version: String,
}

/// The part of the loop's schedule a run keeps (`--resume` may change all of it).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct RunSchedule {
    pub steps: u32,
    /// Evaluate a held-out view every this many steps (0: never during training).
    pub eval_every: u32,
    /// Write the checkpoint every this many steps (0: only at the end).
    pub save_every: u32,
    pub log_every: u32,
    /// Stop after this many seconds of training (evaluations excluded).
    pub max_seconds: Option<f64>,
}

impl RunSchedule {
    /// A run's schedule from the library's: it checkpoints at the end of each evaluation
    /// period unless --save-every says otherwise.
    pub fn of(s: &wgnerf::Schedule) -> Self {
        RunSchedule {
            steps: s.steps,
            eval_every: s.eval_every,
            save_every: s.eval_every,
            log_every: s.log_every,
            max_seconds: s.max_seconds,
        }
    }
}

/// The lock file's name.
pub const LOCK: &str = "train.lock";
/// The manifest's name: one file name a line, each written before the file itself.
pub const MANIFEST: &str = ".wgnerf-run";
/// The most bytes of the lock, the manifest or config.json that are read (each is a few KiB).
const SMALL_FILE: u64 = 1 << 20;

/// Whether `name` is one a run writes (so a foreign file of that name would be overwritten):
/// a plain file name, never a path.
pub fn is_run_file_name(name: &str) -> bool {
    let ck_tmp = format!("{}.tmp", checkpoint::FILE_NAME);
    let plain = !name.contains(['/', '\\']) && !name.contains("..");
    plain
        && (["config.json", "log.jsonl", "summary.json", "psnr.png", checkpoint::FILE_NAME, &ck_tmp]
            .contains(&name)
            || (name.starts_with("eval_") && name.ends_with(".png")))
}

pub struct RunFolder {
    pub dir: PathBuf,
}

/// Holds `train.lock` while alive; removes it when dropped (error paths included).
pub struct RunLock {
    path: PathBuf,
}

impl Drop for RunLock {
    fn drop(&mut self) {
        let _ = std::fs::remove_file(&self.path);
    }
}

/// Whether process `pid` still runs (where that cannot be told, it is taken to run).
fn process_alive(pid: u32) -> bool {
    #[cfg(unix)]
    {
        let Ok(pid) = libc::pid_t::try_from(pid) else { return false };
        // SAFETY: signal 0 only checks that the process exists; pid > 0 names one process.
        pid > 0
            && (unsafe { libc::kill(pid, 0) } == 0
                || std::io::Error::last_os_error().raw_os_error() == Some(libc::EPERM))
    }
    #[cfg(not(unix))]
    {
        let _ = pid;
        true
    }
}

impl RunFolder {
    pub fn create(dir: &Path) -> Result<Self> {
        crate::create_out_folder(dir)?;
        Ok(RunFolder { dir: dir.to_path_buf() })
    }

    pub fn path(&self, name: &str) -> PathBuf {
        self.dir.join(name)
    }

    pub fn checkpoint_path(&self) -> PathBuf {
        self.path(checkpoint::FILE_NAME)
    }

    /// Takes the folder for this process: refuses while another live `train` holds it, takes
    /// over the lock of one that has ended.
    pub fn lock(&self) -> Result<RunLock> {
        let path = self.path(LOCK);
        for _ in 0..2 {
            match std::fs::OpenOptions::new().write(true).create_new(true).open(&path) {
                Ok(mut f) => {
                    let lock = RunLock { path: path.clone() };
                    writeln!(f, "{}", std::process::id()).map_err(|e| Error::io(&path, e))?;
                    return Ok(lock);
                }
                Err(e) if e.kind() == std::io::ErrorKind::AlreadyExists => {}
                Err(e) => return Err(Error::io(&path, e)),
            }
            let text = read_regular_to_string(&path, SMALL_FILE, "lock file")?;
            let pid: u32 = text.trim().parse().map_err(|_| {
                Error::bad_file(&path, "holds no process id: remove it if no train works on this folder")
            })?;
            if process_alive(pid) {
                return Err(Error::bad_file(
                    &path,
                    format!("another train (pid {pid}) is using this run folder; wait for it or choose another --out"),
                ));
            }
            eprintln!("{}: taking over the lock of pid {pid}, which has ended", path.display());
            std::fs::remove_file(&path).map_err(|e| Error::io(&path, e))?;
        }
        Err(Error::bad_file(&path, "another train took this run folder at the same time"))
    }

    /// The files this folder's run wrote, from its manifest.
    pub fn own_files(&self) -> Result<Vec<String>> {
        let path = self.path(MANIFEST);
        if std::fs::symlink_metadata(&path).is_err() {
            return Ok(Vec::new());
        }
        let text = read_regular_to_string(&path, SMALL_FILE, "run manifest")?;
        // Only names a run writes: an edited manifest never points anything outside the folder.
        Ok(text.lines().filter(|l| is_run_file_name(l)).map(String::from).collect())
    }

    /// The path of run file `name`, listed in the manifest before anything writes it; a link
    /// there is refused (writing would go through it, out of the folder).
    pub fn own(&self, name: &str) -> Result<PathBuf> {
        debug_assert!(is_run_file_name(name), "{name} is not a run file's name");
        let at = self.path(name);
        crate::refuse_link(&at, "a run")?;
        if !self.own_files()?.iter().any(|n| n == name) {
            let path = self.path(MANIFEST);
            let mut f = std::fs::OpenOptions::new()
                .create(true)
                .append(true)
                .open(&path)
                .map_err(|e| Error::io(&path, e))?;
            writeln!(f, "{name}").map_err(|e| Error::io(&path, e))?;
        }
        Ok(self.path(name))
    }

    /// Files in the folder that no run of it wrote (sorted).
    pub fn foreign_files(&self) -> Result<Vec<String>> {
        let own = self.own_files()?;
        let entries = std::fs::read_dir(&self.dir).map_err(|e| Error::io(&self.dir, e))?;
        let mut foreign = Vec::new();
        for entry in entries {
            let name = entry.map_err(|e| Error::io(&self.dir, e))?.file_name().to_string_lossy().into_owned();
            if name != LOCK && name != MANIFEST && !own.contains(&name) {
                foreign.push(name);
            }
        }
        foreign.sort();
        Ok(foreign)
    }

    /// Whether a run has written files here.
    pub fn holds_run(&self) -> Result<bool> {
        Ok(!self.own_files()?.is_empty())
    }

    /// Deletes the files the run wrote, and its manifest; nothing else in the folder.
    pub fn clear(&self) -> Result<()> {
        for name in self.own_files()? {
            let path = self.path(&name);
            match std::fs::remove_file(&path) {
                Err(e) if e.kind() != std::io::ErrorKind::NotFound => return Err(Error::io(&path, e)),
                _ => {}
            }
        }
        let path = self.path(MANIFEST);
        std::fs::remove_file(&path)
            .or_else(|e| if e.kind() == std::io::ErrorKind::NotFound { Ok(()) } else { Err(e) })
            .map_err(|e| Error::io(&path, e))
    }

    /// The run's config.json, its schedule and data held to the flags' rules (an edited file
    /// is refused naming it, not the flag it stands for).
    pub fn read_config(dir: &Path) -> Result<RunConfig> {
        let path = dir.join("config.json");
        let text = read_regular_to_string(&path, SMALL_FILE, "run config")?;
        let rc: RunConfig = serde_json::from_str(&text)
            .map_err(|e| Error::bad_file(&path, format!("malformed run config: {e}")))?;
        if let Some(m) = rc.schedule.max_seconds.filter(|m| !(m.is_finite() && *m > 0.0)) {
            return Err(Error::bad_file(
                &path,
                format!("schedule.max_seconds {m} must be a positive number"),
            ));
        }
        let d = rc.data.downscale;
        if !(1..=wgnerf::dataset::DOWNSCALE_MAX).contains(&d) {
            return Err(Error::bad_file(
                &path,
                format!("data.downscale {d} must be between 1 and {}", wgnerf::dataset::DOWNSCALE_MAX),
            ));
        }
        Ok(rc)
    }

    pub fn write_config(&self, config: &RunConfig) -> Result<()> {
        crate::write_json(&self.own("config.json")?, config)
    }

    /// The checkpoint, or an error that says why there is none yet and when the first comes.
    pub fn checkpoint_or_explain(&self) -> Result<PathBuf> {
        let path = self.checkpoint_path();
        if path.is_file() {
            return Ok(path);
        }
        if !self.path("config.json").is_file() {
            return Err(Error::dataset(&self.dir, "holds neither a checkpoint nor a run's config.json"));
        }
        let rc = Self::read_config(&self.dir)?;
        let s = &rc.schedule;
        let done = self.read_log()?.last().and_then(|r| r.get("step")?.as_u64()).unwrap_or(0);
        let (first, period) = match s.save_every {
            0 => (s.steps, "only at the end".to_string()),
            n => (n.min(s.steps), format!("every {n} steps")),
        };
        Err(Error::dataset(
            &self.dir,
            format!(
                "no checkpoint yet: the run writes its first at step {first} ({period}; step {done} of {} logged so far)",
                s.steps
            ),
        ))
    }

    pub fn save_checkpoint(&self, ck: &Checkpoint) -> Result<()> {
        // The library writes a temporary file beside the checkpoint first.
        self.own(&format!("{}.tmp", checkpoint::FILE_NAME))?;
        ck.save(&self.own(checkpoint::FILE_NAME)?)
    }

    /// Log records, in order (an unreadable trailing line from an interrupted write is dropped).
    pub fn read_log(&self) -> Result<Vec<serde_json::Value>> {
        let path = self.path("log.jsonl");
        if !path.exists() {
            return Ok(Vec::new());
        }
        let text = read_regular_to_string(&path, MAX_TEXT, "training log")?;
        Ok(text.lines().filter_map(|l| serde_json::from_str(l).ok()).collect())
    }

    /// Keeps only the log records up to `step` (those past a resumed checkpoint are redone).
    pub fn truncate_log(&self, step: u32) -> Result<Vec<serde_json::Value>> {
        let kept: Vec<_> = self
            .read_log()?
            .into_iter()
            .filter(|r| r.get("step").and_then(|s| s.as_u64()).is_some_and(|s| s <= step as u64))
            .collect();
        let path = self.own("log.jsonl")?;
        let mut text = String::new();
        for r in &kept {
            text.push_str(&r.to_string());
            text.push('\n');
        }
        std::fs::write(&path, text).map_err(|e| Error::io(&path, e))?;
        Ok(kept)
    }

    pub fn append_log(&self, record: &serde_json::Value) -> Result<()> {
        let path = self.own("log.jsonl")?;
        let mut f = std::fs::OpenOptions::new()
            .create(true)
            .append(true)
            .open(&path)
            .map_err(|e| Error::io(&path, e))?;
        writeln!(f, "{record}").map_err(|e| Error::io(&path, e))
    }

    /// psnr.png from the log's train and validation PSNR.
    pub fn plot(&self) -> Result<()> {
        let log = self.read_log()?;
        let series = |key: &str| -> Vec<(u32, f64)> {
            log.iter()
                .filter_map(|r| Some((r.get("step")?.as_u64()? as u32, r.get(key)?.as_f64()?)))
                .filter(|p| p.1.is_finite())
                .collect()
        };
        picture::save(
            &crate::plot::psnr_plot(&series("train_psnr"), &series("val_psnr"))?,
            &self.own("psnr.png")?,
        )
    }
}
