//! The run folder `train` writes: config.json, log.jsonl, the checkpoint, evaluation
//! pictures, psnr.png and summary.json.

use std::io::Write;
use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};
use wgnerf::checkpoint::{self, Checkpoint};
use wgnerf::config::TrainConfig;
use wgnerf::{picture, Error, Result};

use crate::DataSource;

/// What config.json holds: enough to resume the run or render from it.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct RunConfig {
    pub data: DataSource,
    pub train: TrainConfig,
    pub steps: u32,
    pub eval_every: u32,
    pub log_every: u32,
    pub wgnerf_version: String,
}

pub struct RunFolder {
    pub dir: PathBuf,
}

impl RunFolder {
    pub fn create(dir: &Path) -> Result<Self> {
        std::fs::create_dir_all(dir).map_err(|e| Error::io(dir, e))?;
        Ok(RunFolder { dir: dir.to_path_buf() })
    }

    pub fn path(&self, name: &str) -> PathBuf {
        self.dir.join(name)
    }

    pub fn checkpoint_path(&self) -> PathBuf {
        self.path(checkpoint::FILE_NAME)
    }

    /// Whether a run has trained here (a config.json alone is a start that never trained).
    pub fn holds_run(&self) -> bool {
        ["log.jsonl", checkpoint::FILE_NAME].iter().any(|f| self.path(f).exists())
    }

    /// Deletes the files a run writes (and nothing else in the folder).
    pub fn clear(&self) -> Result<()> {
        let entries = std::fs::read_dir(&self.dir).map_err(|e| Error::io(&self.dir, e))?;
        for entry in entries {
            let path = entry.map_err(|e| Error::io(&self.dir, e))?.path();
            let name = path.file_name().and_then(|n| n.to_str()).unwrap_or("");
            let ours = ["config.json", "log.jsonl", "summary.json", "psnr.png", checkpoint::FILE_NAME]
                .contains(&name)
                || (name.starts_with("eval_") && name.ends_with(".png"));
            if ours && path.is_file() {
                std::fs::remove_file(&path).map_err(|e| Error::io(&path, e))?;
            }
        }
        Ok(())
    }

    pub fn read_config(dir: &Path) -> Result<RunConfig> {
        let path = dir.join("config.json");
        let text = std::fs::read_to_string(&path).map_err(|e| Error::io(&path, e))?;
        serde_json::from_str(&text).map_err(|e| Error::bad_file(&path, format!("malformed run config: {e}")))
    }

    pub fn write_config(&self, config: &RunConfig) -> Result<()> {
        crate::write_json(&self.path("config.json"), config)
    }

    pub fn save_checkpoint(&self, ck: &Checkpoint) -> Result<()> {
        ck.save(&self.checkpoint_path())
    }

    /// Log records, in order (an unreadable trailing line from an interrupted write is dropped).
    pub fn read_log(&self) -> Result<Vec<serde_json::Value>> {
        let path = self.path("log.jsonl");
        if !path.exists() {
            return Ok(Vec::new());
        }
        let text = std::fs::read_to_string(&path).map_err(|e| Error::io(&path, e))?;
        Ok(text.lines().filter_map(|l| serde_json::from_str(l).ok()).collect())
    }

    /// Keeps only the log records up to `step` (those past a resumed checkpoint are redone).
    pub fn truncate_log(&self, step: u32) -> Result<Vec<serde_json::Value>> {
        let kept: Vec<_> = self
            .read_log()?
            .into_iter()
            .filter(|r| r.get("step").and_then(|s| s.as_u64()).is_some_and(|s| s <= step as u64))
            .collect();
        let path = self.path("log.jsonl");
        let mut text = String::new();
        for r in &kept {
            text.push_str(&r.to_string());
            text.push('\n');
        }
        std::fs::write(&path, text).map_err(|e| Error::io(&path, e))?;
        Ok(kept)
    }

    pub fn append_log(&self, record: &serde_json::Value) -> Result<()> {
        let path = self.path("log.jsonl");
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
            &picture::psnr_plot(&series("train_psnr"), &series("val_psnr"))?,
            &self.path("psnr.png"),
        )
    }
}
