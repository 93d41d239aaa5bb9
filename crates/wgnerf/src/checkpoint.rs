//! Checkpoints: a small binary format, written to a temporary file and renamed into place.
//!
//! Layout (all integers and floats little-endian):
//!
//! | bytes | content |
//! |---|---|
//! | 8 | magic `WGNERFCK` |
//! | 4 | format version (u32, currently 1) |
//! | 4 | header length H (u32) |
//! | H | header, UTF-8 JSON: `config` (the `TrainConfig`, network included), `step`, `n_params`, `tensors` (name, shape, offset in the parameter vector), `optimizer` (`adam`, its betas and eps), `sections` |
//! | 4·n_params × 3 | f32 sections in header order: `params`, `adam_m`, `adam_v` |
//! | 8 | FNV-1a 64 hash of every byte before it |

use std::io::Write;
use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use crate::config::TrainConfig;
use crate::error::{Error, Result};
use crate::trainer::TrainState;

pub const MAGIC: &[u8; 8] = b"WGNERFCK";
pub const VERSION: u32 = 1;
/// The file name `train` keeps in a run folder.
pub const FILE_NAME: &str = "checkpoint.wgnerf";
const SECTIONS: [&str; 3] = ["params", "adam_m", "adam_v"];

#[derive(Serialize, Deserialize)]
struct Tensor {
    name: String,
    shape: Vec<u32>,
    offset: u32,
}

#[derive(Serialize, Deserialize)]
struct Optimizer {
    kind: String,
    beta1: f64,
    beta2: f64,
    eps: f64,
}

#[derive(Serialize, Deserialize)]
struct Header {
    config: TrainConfig,
    step: u32,
    n_params: u32,
    tensors: Vec<Tensor>,
    optimizer: Optimizer,
    sections: Vec<String>,
}

/// A training configuration and the state it reached.
#[derive(Clone, Debug, PartialEq)]
pub struct Checkpoint {
    pub config: TrainConfig,
    pub state: TrainState,
}

fn fnv1a(bytes: &[u8]) -> u64 {
    bytes.iter().fold(0xcbf2_9ce4_8422_2325u64, |h, &b| (h ^ b as u64).wrapping_mul(0x0000_0100_0000_01b3))
}

impl Checkpoint {
    pub fn to_bytes(&self) -> Result<Vec<u8>> {
        let layout = self.config.net.layout()?;
        let n = layout.n_params;
        let s = &self.state;
        if [s.params.len(), s.m.len(), s.v.len()].iter().any(|&l| l != n as usize) {
            return Err(Error::config("checkpoint state does not match its network"));
        }
        let header = Header {
            config: self.config.clone(),
            step: s.step,
            n_params: n,
            tensors: layout
                .tensors()
                .into_iter()
                .map(|(name, shape, offset)| Tensor { name, shape, offset })
                .collect(),
            optimizer: Optimizer {
                kind: "adam".into(),
                beta1: self.config.beta1,
                beta2: self.config.beta2,
                eps: self.config.eps,
            },
            sections: SECTIONS.iter().map(|s| s.to_string()).collect(),
        };
        let json =
            serde_json::to_vec(&header).map_err(|e| Error::config(format!("checkpoint header: {e}")))?;
        let mut out = Vec::with_capacity(16 + json.len() + 12 * n as usize + 8);
        out.extend_from_slice(MAGIC);
        out.extend_from_slice(&VERSION.to_le_bytes());
        out.extend_from_slice(&(json.len() as u32).to_le_bytes());
        out.extend_from_slice(&json);
        for section in [&s.params, &s.m, &s.v] {
            for v in section.iter() {
                out.extend_from_slice(&v.to_le_bytes());
            }
        }
        let hash = fnv1a(&out);
        out.extend_from_slice(&hash.to_le_bytes());
        Ok(out)
    }

    /// Parses a checkpoint; `path` only names the source in errors.
    pub fn from_bytes(bytes: &[u8], path: &Path) -> Result<Self> {
        let bad = |reason: String| Error::bad_file(path, reason);
        if bytes.is_empty() {
            return Err(bad("empty file, not a wgnerf checkpoint".into()));
        }
        if bytes.len() < 16 || &bytes[..8] != MAGIC {
            return Err(bad("not a wgnerf checkpoint (bad magic)".into()));
        }
        let version = u32::from_le_bytes(bytes[8..12].try_into().expect("4 bytes"));
        if version != VERSION {
            return Err(bad(format!("checkpoint format version {version}, this build reads {VERSION}")));
        }
        let hlen = u32::from_le_bytes(bytes[12..16].try_into().expect("4 bytes")) as usize;
        let body = 16usize
            .checked_add(hlen)
            .filter(|&e| e <= bytes.len())
            .ok_or_else(|| bad("truncated (header)".into()))?;
        let header: Header =
            serde_json::from_slice(&bytes[16..body]).map_err(|e| bad(format!("corrupt header: {e}")))?;
        let n = header.n_params as usize;
        let expect = body + 12 * n + 8;
        if bytes.len() != expect {
            return Err(bad(format!(
                "truncated or padded: {} bytes, the header implies {expect}",
                bytes.len()
            )));
        }
        let stored = u64::from_le_bytes(bytes[expect - 8..].try_into().expect("8 bytes"));
        if fnv1a(&bytes[..expect - 8]) != stored {
            return Err(bad("corrupt: checksum mismatch".into()));
        }
        if header.sections != SECTIONS {
            return Err(bad(format!("unexpected sections {:?}", header.sections)));
        }
        let layout = header.config.net.layout().map_err(|e| bad(format!("invalid network: {e}")))?;
        if layout.n_params as usize != n {
            return Err(bad(format!("{n} parameters, its network needs {}", layout.n_params)));
        }
        let read = |i: usize| -> Vec<f32> {
            bytes[body + 4 * n * i..body + 4 * n * (i + 1)]
                .chunks_exact(4)
                .map(|c| f32::from_le_bytes(c.try_into().expect("4 bytes")))
                .collect()
        };
        Ok(Checkpoint {
            config: header.config,
            state: TrainState { step: header.step, params: read(0), m: read(1), v: read(2) },
        })
    }

    /// Writes `path` atomically: a temporary file beside it, flushed, then renamed.
    pub fn save(&self, path: &Path) -> Result<()> {
        let bytes = self.to_bytes()?;
        let tmp = tmp_path(path);
        let mut f = std::fs::File::create(&tmp).map_err(|e| Error::io(&tmp, e))?;
        f.write_all(&bytes).and_then(|_| f.sync_all()).map_err(|e| Error::io(&tmp, e))?;
        drop(f);
        std::fs::rename(&tmp, path).map_err(|e| Error::io(path, e))
    }

    /// Reads a checkpoint file, or the checkpoint in a run folder.
    pub fn load(path: &Path) -> Result<Self> {
        let file = resolve(path);
        let bytes = std::fs::read(&file).map_err(|e| Error::io(&file, e))?;
        Self::from_bytes(&bytes, &file)
    }
}

/// `path` itself, or the checkpoint file inside it when it is a run folder.
pub fn resolve(path: &Path) -> PathBuf {
    if path.is_dir() {
        path.join(FILE_NAME)
    } else {
        path.to_path_buf()
    }
}

fn tmp_path(path: &Path) -> PathBuf {
    let mut name = path.file_name().map(|n| n.to_os_string()).unwrap_or_default();
    name.push(".tmp");
    path.with_file_name(name)
}
