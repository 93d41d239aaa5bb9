//! One error type for the library: every variant names what went wrong and, where a file is
//! involved, which file, so callers can print it as a one-line message.

use std::path::{Path, PathBuf};

#[derive(Debug, thiserror::Error)]
pub enum Error {
    /// No adapter at all, or none matching the user's choice.
    #[error("{0}")]
    NoAdapter(String),
    /// The adapter lacks a limit or feature the configuration needs.
    #[error("GPU adapter '{adapter}' cannot run this configuration: {reason}")]
    Unsupported { adapter: String, reason: String },
    /// wgpu reported an error (device request, pipeline creation, device loss).
    #[error("GPU error: {0}")]
    Gpu(String),
    /// A file exists but its content is wrong.
    #[error("{}: {reason}", path.display())]
    BadFile { path: PathBuf, reason: String },
    /// A file or folder could not be read or written.
    #[error("{}: {source}", path.display())]
    Io {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    /// A dataset is unusable as a whole (no layout recognised, empty split, ...).
    #[error("{}: {reason}", path.display())]
    Dataset { path: PathBuf, reason: String },
    /// Training produced non-finite numbers; the last good checkpoint is kept.
    #[error("training diverged at step {step}: {what} (the last checkpoint before it is kept)")]
    Diverged { step: u32, what: String },
    /// The user asked for something inconsistent (bad flag values, incompatible checkpoint).
    #[error("{0}")]
    Config(String),
}

pub type Result<T, E = Error> = std::result::Result<T, E>;

impl Error {
    pub fn bad_file(path: impl AsRef<Path>, reason: impl Into<String>) -> Self {
        Error::BadFile { path: path.as_ref().to_path_buf(), reason: reason.into() }
    }

    pub fn io(path: impl AsRef<Path>, source: std::io::Error) -> Self {
        Error::Io { path: path.as_ref().to_path_buf(), source }
    }

    pub fn dataset(path: impl AsRef<Path>, reason: impl Into<String>) -> Self {
        Error::Dataset { path: path.as_ref().to_path_buf(), reason: reason.into() }
    }

    pub fn config(reason: impl Into<String>) -> Self {
        Error::Config(reason.into())
    }
}
