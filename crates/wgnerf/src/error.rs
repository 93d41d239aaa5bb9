//! One error type for the library: every variant names what went wrong and, where a file is
//! involved, which file, so callers can print it as a one-line message.

use std::path::{Path, PathBuf};

/// What went wrong, printable as one line (`error: {e}`).
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum Error {
    /// No adapter at all, or none matching the user's choice.
    #[error("{0}")]
    NoAdapter(String),
    /// The adapter lacks a limit or feature the configuration needs.
    #[error("GPU adapter '{adapter}' cannot run this configuration: {reason}")]
    Unsupported {
        /// The adapter's name.
        adapter: String,
        /// The limit or feature, and the value needed.
        reason: String,
    },
    /// wgpu reported an error (device request, pipeline creation, device loss); wgpu's
    /// multi-line reports print on one line.
    #[error("GPU error: {}", .0.split_whitespace().collect::<Vec<_>>().join(" "))]
    Gpu(String),
    /// A file exists but its content is wrong.
    #[error("{}: {reason}", path.display())]
    BadFile {
        /// The file.
        path: PathBuf,
        /// What is wrong with it.
        reason: String,
    },
    /// A file or folder could not be read or written.
    #[error("{}: {source}", path.display())]
    Io {
        /// The file or folder.
        path: PathBuf,
        /// What the system said.
        #[source]
        source: std::io::Error,
    },
    /// A dataset is unusable as a whole (no layout recognised, empty split, ...).
    #[error("{}: {reason}", path.display())]
    Dataset {
        /// The dataset folder.
        path: PathBuf,
        /// Why it is unusable.
        reason: String,
    },
    /// Training produced non-finite numbers (the trainer is not usable past this step).
    #[error("training diverged at step {step}: {what}")]
    Diverged {
        /// The step whose loss was not finite.
        step: u32,
        /// What was not finite.
        what: String,
    },
    /// A configuration value no run could use: `setting` is its name in the configuration
    /// (`samples_per_step`, `grid.levels`; a tool maps it to its flag).
    #[error("{setting} {problem}")]
    Setting {
        /// The field, dotted where nested.
        setting: String,
        /// The value and the rule it breaks.
        problem: String,
    },
    /// The user asked for something inconsistent (an incompatible checkpoint, a bad file name).
    #[error("{0}")]
    Config(String),
    /// A render's progress callback asked it to stop ([`Model::render_with_progress`](crate::Model::render_with_progress)).
    #[error("the render was stopped before it finished")]
    Stopped,
}

/// wgnerf's results.
pub type Result<T, E = Error> = std::result::Result<T, E>;

impl Error {
    /// `path` holds something wrong: `reason` says what.
    pub fn bad_file(path: impl AsRef<Path>, reason: impl Into<String>) -> Self {
        Error::BadFile { path: path.as_ref().to_path_buf(), reason: reason.into() }
    }

    /// Reading or writing `path` failed.
    pub fn io(path: impl AsRef<Path>, source: std::io::Error) -> Self {
        Error::Io { path: path.as_ref().to_path_buf(), source }
    }

    /// The dataset at `path` is unusable: `reason` says why.
    pub fn dataset(path: impl AsRef<Path>, reason: impl Into<String>) -> Self {
        Error::Dataset { path: path.as_ref().to_path_buf(), reason: reason.into() }
    }

    /// Configuration field `setting` holds a value no run could use: `problem` gives it and the
    /// rule.
    pub fn setting(setting: impl Into<String>, problem: impl Into<String>) -> Self {
        Error::Setting { setting: setting.into(), problem: problem.into() }
    }

    /// The request is inconsistent: `reason` says how.
    pub fn config(reason: impl Into<String>) -> Self {
        Error::Config(reason.into())
    }
}
