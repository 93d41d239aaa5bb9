//! Checkpoints: a small binary format, written to a temporary file and renamed into place.
//!
//! Layout (all integers and floats little-endian):
//!
//! | bytes | content |
//! |---|---|
//! | 8 | magic `WGNERFCK` |
//! | 4 | format version (u32: 2; version 1 files still load) |
//! | 4 | header length H (u32, at most 16 MiB) |
//! | H | header, UTF-8 JSON: `model` (the tagged model configuration: `"model": "seed"` or `"ngp"` with its fields), `step`, `n_params`, `ranges` (each parameter range: name, offset, length, its tensors with shape and offset), `optimizer` (`adam`, betas), `sections` (name, dtype `f32`/`u32`, length) |
//! | … | the sections in header order: `params/<range>` for every range, then `adam_m/<range>`, `adam_v/<range>`; with an occupancy grid `occupancy/density` (f32 per cell) and `occupancy/bits` (u32 per 32 cells) |
//! | 8 | FNV-1a 64 hash of every byte before it |
//!
//! Version 1 (the seed model only): header `config` (its `TrainConfig`), `step`, `n_params`,
//! `tensors`, `optimizer`, `sections`; then `params`, `adam_m`, `adam_v`; then the hash.
//!
//! Reading checks, before it allocates: a regular file, at most `MAX_BYTES`, the header's
//! configuration valid by the same rules as the flags, and the file's length exactly what the
//! header implies; then the hash, then that every number is finite.

use std::io::{Read, Write};
use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use serde::de::DeserializeOwned;

use crate::error::{Error, Result};
use crate::params::ParamRange;
pub use crate::state::{OccupancyState, TrainState};

/// The first bytes of every checkpoint file.
pub const MAGIC: &[u8; 8] = b"WGNERFCK";
/// The format version written (version 1 still reads).
pub const VERSION: u32 = 2;
/// The file name `train` keeps in a run folder.
pub const FILE_NAME: &str = "checkpoint.wgnerf";
/// Largest checkpoint read.
pub const MAX_BYTES: u64 = 8 << 30;
const MAX_HEADER: u32 = 16 << 20;

/// What the format needs of a tagged model configuration: it knows tensors and this, not
/// models (`crate::models::ModelConfig` implements it).
pub trait CheckpointConfig: Clone + Serialize + DeserializeOwned {
    /// Refuses values no run could use.
    fn validate(&self) -> Result<()>;
    /// The parameter ranges, in parameter-vector order.
    fn ranges(&self) -> Result<Vec<ParamRange>>;
    /// Cells of the estimator's state (0: none).
    fn estimator_cells(&self) -> u32;
    /// Adam's betas.
    fn betas(&self) -> (f64, f64);
    /// The configuration of a version-1 file, whose header held the seed model's untagged.
    fn from_version_1(config: serde_json::Value) -> Result<Self>;
}

/// A model configuration and the state training reached: what [`Model`](crate::Model)
/// renders and [`Trainer::resume`](crate::Trainer::resume) continues (the crate root's
/// `Checkpoint` is this for [`ModelConfig`](crate::ModelConfig)).
///
/// ```no_run
/// let ck = wgnerf::Checkpoint::load(std::path::Path::new("runs/latest"))?;
/// println!("{} model at step {}", ck.model.name(), ck.state.step);
/// # Ok::<(), wgnerf::Error>(())
/// ```
#[derive(Clone, Debug, PartialEq)]
pub struct Checkpoint<C> {
    /// The model and its whole configuration.
    pub model: C,
    /// Step, parameters and Adam's moments.
    pub state: TrainState,
    /// Present exactly when the model has an occupancy grid.
    pub occupancy: Option<OccupancyState>,
    /// Seconds of training it took, where known (files before the count have none).
    pub seconds: Option<f64>,
}

#[derive(Serialize, Deserialize)]
struct Optimizer {
    kind: String,
    beta1: f64,
    beta2: f64,
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
struct Section {
    name: String,
    dtype: String,
    len: u64,
}

#[derive(Serialize, Deserialize)]
#[serde(bound = "C: CheckpointConfig")]
struct Header<C> {
    model: C,
    step: u32,
    n_params: u32,
    ranges: Vec<ParamRange>,
    optimizer: Optimizer,
    sections: Vec<Section>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    seconds: Option<f64>,
    /// The occupancy grid's `measured`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    measured: Option<crate::state::RayBudget>,
}

#[derive(Deserialize)]
struct HeaderV1 {
    config: serde_json::Value,
    step: u32,
    n_params: u32,
    sections: Vec<String>,
}

fn fnv1a(bytes: &[u8]) -> u64 {
    bytes.iter().fold(0xcbf2_9ce4_8422_2325u64, |h, &b| (h ^ b as u64).wrapping_mul(0x0000_0100_0000_01b3))
}

/// The sections a model's checkpoint holds, in order.
fn sections_of<C: CheckpointConfig>(model: &C) -> Result<(Vec<ParamRange>, Vec<Section>)> {
    let ranges = model.ranges()?;
    let mut sections = Vec::new();
    for kind in ["params", "adam_m", "adam_v"] {
        for r in &ranges {
            sections.push(Section {
                name: format!("{kind}/{}", r.name),
                dtype: "f32".into(),
                len: r.len as u64,
            });
        }
    }
    let cells = model.estimator_cells() as u64;
    if cells > 0 {
        sections.push(Section { name: "occupancy/density".into(), dtype: "f32".into(), len: cells });
        sections.push(Section {
            name: "occupancy/bits".into(),
            dtype: "u32".into(),
            len: cells.div_ceil(32),
        });
    }
    Ok((ranges, sections))
}

impl<C: CheckpointConfig> Checkpoint<C> {
    /// Why no run could use this checkpoint, if so: a model configuration that does not
    /// validate, a state or occupancy grid of other sizes than the model's, a number that is
    /// not finite (a diverged run), an impossible measurement or time.
    pub fn check(&self) -> std::result::Result<(), String> {
        self.model.validate().map_err(|e| format!("invalid model configuration: {e}"))?;
        let n = self.model.ranges().map_err(|e| e.to_string())?.last().map_or(0, |r| r.end()) as usize;
        let s = &self.state;
        if [s.params.len(), s.m.len(), s.v.len()].iter().any(|&l| l != n) {
            return Err(format!(
                "{}, {} and {} parameters and Adam moments, its model has {n}",
                s.params.len(),
                s.m.len(),
                s.v.len()
            ));
        }
        let grid = self.occupancy.as_ref().map_or(&[][..], |o| &o.density[..]);
        if let Some(i) =
            [&s.params, &s.m, &s.v, grid].iter().flat_map(|v| v.iter()).position(|v| !v.is_finite())
        {
            return Err(format!(
                "step {}: value {i} of the parameters, Adam moments or occupancy grid is NaN or infinite (a diverged run)",
                s.step
            ));
        }
        let cells = self.model.estimator_cells() as usize;
        match &self.occupancy {
            Some(o) if o.density.len() == cells && o.bits.len() == cells.div_ceil(32) => {}
            None if cells == 0 => {}
            _ => return Err(format!("its occupancy grid does not match its model's {cells} cells")),
        }
        if let Some(m) = self.occupancy.as_ref().and_then(|o| o.measured).filter(|m| !m.is_valid()) {
            return Err(format!("{m:?}: not a measurement of this model's samples"));
        }
        if let Some(t) = self.seconds.filter(|t| !(t.is_finite() && *t >= 0.0)) {
            return Err(format!("{t} seconds of training: not a time"));
        }
        Ok(())
    }

    /// The file's bytes (see the module documentation for the layout).
    pub fn to_bytes(&self) -> Result<Vec<u8>> {
        self.check().map_err(|reason| Error::config(format!("refusing to checkpoint: {reason}")))?;
        let (ranges, sections) = sections_of(&self.model)?;
        let n = ranges.last().map_or(0, |r| r.end());
        let s = &self.state;
        let cells = self.model.estimator_cells() as usize;
        let (beta1, beta2) = self.model.betas();
        let header = Header {
            model: self.model.clone(),
            step: s.step,
            n_params: n,
            ranges: ranges.clone(),
            optimizer: Optimizer { kind: "adam".into(), beta1, beta2 },
            sections,
            seconds: self.seconds,
            measured: self.occupancy.as_ref().and_then(|o| o.measured),
        };
        let json =
            serde_json::to_vec(&header).map_err(|e| Error::config(format!("checkpoint header: {e}")))?;
        let mut out = Vec::with_capacity(16 + json.len() + 12 * n as usize + 5 * cells + 8);
        out.extend_from_slice(MAGIC);
        out.extend_from_slice(&VERSION.to_le_bytes());
        out.extend_from_slice(&(json.len() as u32).to_le_bytes());
        out.extend_from_slice(&json);
        for section in [&s.params, &s.m, &s.v] {
            for r in &ranges {
                for v in &section[r.span()] {
                    out.extend_from_slice(&v.to_le_bytes());
                }
            }
        }
        if let Some(o) = &self.occupancy {
            o.density.iter().for_each(|v| out.extend_from_slice(&v.to_le_bytes()));
            o.bits.iter().for_each(|v| out.extend_from_slice(&v.to_le_bytes()));
        }
        let hash = fnv1a(&out);
        out.extend_from_slice(&hash.to_le_bytes());
        Ok(out)
    }

    /// Parses a checkpoint; `path` only names the source in errors.
    pub fn from_bytes(bytes: &[u8], path: &Path) -> Result<Self> {
        let bad = |reason: String| Error::bad_file(path, reason);
        let (version, hlen) = prefix(bytes, path)?;
        let body = 16 + hlen as usize;
        if bytes.len() < body {
            return Err(bad("truncated (header)".into()));
        }
        let expect = body as u64 + header_payload::<C>(version, &bytes[16..body], path)?.1 + 8;
        if bytes.len() as u64 != expect {
            return Err(bad(format!(
                "truncated or padded: {} bytes, the header implies {expect}",
                bytes.len()
            )));
        }
        let expect = expect as usize;
        let stored = u64::from_le_bytes(bytes[expect - 8..].try_into().expect("8 bytes"));
        if fnv1a(&bytes[..expect - 8]) != stored {
            return Err(bad("corrupt: checksum mismatch".into()));
        }
        let mut words = bytes[body..expect - 8].chunks_exact(4).map(|c| c.try_into().expect("4 bytes"));
        let mut f32s = |n: usize| -> Vec<f32> { words.by_ref().take(n).map(f32::from_le_bytes).collect() };
        let ck = match version {
            1 => {
                let h: HeaderV1 =
                    serde_json::from_slice(&bytes[16..body]).expect("checked by header_payload");
                let n = h.n_params as usize;
                let state = TrainState { step: h.step, params: f32s(n), m: f32s(n), v: f32s(n) };
                Checkpoint {
                    model: C::from_version_1(h.config).expect("checked by header_payload"),
                    state,
                    occupancy: None,
                    seconds: None,
                }
            }
            _ => {
                let h: Header<C> =
                    serde_json::from_slice(&bytes[16..body]).expect("checked by header_payload");
                let n = h.n_params as usize;
                let mut vecs = [vec![0.0; n], vec![0.0; n], vec![0.0; n]];
                for v in vecs.iter_mut() {
                    for r in &h.ranges {
                        v[r.span()].copy_from_slice(&f32s(r.len as usize));
                    }
                }
                let cells = h.model.estimator_cells() as usize;
                let occupancy = (cells > 0).then(|| {
                    let density = f32s(cells);
                    let bits = f32s(cells.div_ceil(32)).into_iter().map(f32::to_bits).collect();
                    OccupancyState { density, bits, measured: h.measured }
                });
                if h.measured.is_some_and(|m| !m.is_valid() || cells == 0) {
                    return Err(bad(format!("{:?}: not a measurement of this model's samples", h.measured)));
                }
                let [params, m, v] = vecs;
                let state = TrainState { step: h.step, params, m, v };
                Checkpoint { model: h.model, state, occupancy, seconds: h.seconds }
            }
        };
        ck.check().map_err(bad)?;
        Ok(ck)
    }

    /// Writes `path` atomically: a temporary file beside it (`path` + `.tmp`), flushed, then
    /// renamed; a write or rename that fails (a full disk) removes the temporary file.
    pub fn save(&self, path: &Path) -> Result<()> {
        let bytes = self.to_bytes()?;
        let tmp = tmp_path(path);
        let mut f = std::fs::File::create(&tmp).map_err(|e| Error::io(&tmp, e))?;
        if let Err(e) = f.write_all(&bytes).and_then(|_| f.sync_all()) {
            drop(f);
            let _ = std::fs::remove_file(&tmp);
            return Err(Error::io(&tmp, e));
        }
        drop(f);
        std::fs::rename(&tmp, path).map_err(|e| {
            let _ = std::fs::remove_file(&tmp);
            Error::io(path, e)
        })
    }

    /// Reads a checkpoint file, or the checkpoint in a run folder, checking its kind, size and
    /// header before reading the rest.
    pub fn load(path: &Path) -> Result<Self> {
        let file = resolve(path);
        let meta = std::fs::metadata(&file).map_err(|e| Error::io(&file, e))?;
        if !meta.is_file() {
            return Err(Error::bad_file(&file, "is not a regular file"));
        }
        if meta.len() > MAX_BYTES {
            return Err(Error::bad_file(
                &file,
                format!("{} bytes, more than any checkpoint ({MAX_BYTES})", meta.len()),
            ));
        }
        let mut f = std::fs::File::open(&file).map_err(|e| Error::io(&file, e))?;
        let mut head = vec![0u8; 16.min(meta.len() as usize)];
        f.read_exact(&mut head).map_err(|e| Error::io(&file, e))?;
        let (version, hlen) = prefix(&head, &file)?;
        if 16 + hlen as u64 > meta.len() {
            return Err(Error::bad_file(&file, "truncated (header)"));
        }
        let mut header = vec![0u8; hlen as usize];
        f.read_exact(&mut header).map_err(|e| Error::io(&file, e))?;
        let expect = 16 + hlen as u64 + header_payload::<C>(version, &header, &file)?.1 + 8;
        if meta.len() != expect {
            return Err(Error::bad_file(
                &file,
                format!("truncated or padded: {} bytes, the header implies {expect}", meta.len()),
            ));
        }
        let mut bytes = head;
        bytes.extend_from_slice(&header);
        f.read_to_end(&mut bytes).map_err(|e| Error::io(&file, e))?;
        Self::from_bytes(&bytes, &file)
    }
}

/// Magic, version and header length of the first 16 bytes.
fn prefix(bytes: &[u8], path: &Path) -> Result<(u32, u32)> {
    let bad = |reason: String| Error::bad_file(path, reason);
    if bytes.is_empty() {
        return Err(bad("empty file, not a wgnerf checkpoint".into()));
    }
    if bytes.len() < 16 || &bytes[..8] != MAGIC {
        return Err(bad("not a wgnerf checkpoint (bad magic)".into()));
    }
    let version = u32::from_le_bytes(bytes[8..12].try_into().expect("4 bytes"));
    if version != 1 && version != VERSION {
        return Err(bad(format!("checkpoint format version {version}, this build reads 1 and {VERSION}")));
    }
    let hlen = u32::from_le_bytes(bytes[12..16].try_into().expect("4 bytes"));
    if hlen > MAX_HEADER {
        return Err(bad(format!("header of {hlen} bytes, more than any checkpoint's")));
    }
    Ok((version, hlen))
}

/// Checks a header against its model (the same rules as the flags) and returns the model's
/// config and the byte length of the sections it announces.
fn header_payload<C: CheckpointConfig>(version: u32, header: &[u8], path: &Path) -> Result<(C, u64)> {
    let bad = |reason: String| Error::bad_file(path, reason);
    let (model, n, sections) = if version == 1 {
        let h: HeaderV1 = serde_json::from_slice(header).map_err(|e| bad(format!("corrupt header: {e}")))?;
        if h.sections != ["params", "adam_m", "adam_v"] {
            return Err(bad(format!("unexpected sections {:?}", h.sections)));
        }
        let n = h.n_params as u64;
        let sections = (0..3).map(|_| Section { name: String::new(), dtype: "f32".into(), len: n }).collect();
        let model = C::from_version_1(h.config).map_err(|e| bad(format!("corrupt header: {e}")))?;
        (model, h.n_params, sections)
    } else {
        let h: Header<C> = serde_json::from_slice(header).map_err(|e| bad(format!("corrupt header: {e}")))?;
        h.model.validate().map_err(|e| bad(format!("invalid model configuration: {e}")))?;
        let (ranges, sections) = sections_of(&h.model).map_err(|e| bad(e.to_string()))?;
        if h.ranges != ranges || h.sections != sections {
            return Err(bad("its parameter ranges or sections do not match its model configuration".into()));
        }
        let (b1, b2) = h.model.betas();
        if h.optimizer.kind != "adam" || h.optimizer.beta1 != b1 || h.optimizer.beta2 != b2 {
            return Err(bad("its optimizer does not match its model configuration".into()));
        }
        (h.model, h.n_params, h.sections)
    };
    model.validate().map_err(|e| bad(format!("invalid model configuration: {e}")))?;
    let need = model.ranges().map_err(|e| bad(e.to_string()))?.last().map_or(0, |r| r.end());
    if n != need {
        return Err(bad(format!("{n} parameters, its model needs {need}")));
    }
    Ok((model, sections.iter().map(|s| 4 * s.len).sum()))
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
