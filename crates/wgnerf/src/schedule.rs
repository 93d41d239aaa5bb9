//! How long a run trains and how often it looks: [`Schedule`].

use crate::error::{Error, Result};

/// How long to train and how often to look: built with [`Schedule::steps`] (or `Default`) and
/// field assignment.
#[derive(Clone, Copy, Debug)]
#[non_exhaustive]
pub struct Schedule {
    /// Train until this many steps are done.
    pub steps: u32,
    /// Evaluate one held-out view every this many steps, then tell the observer the period
    /// ended (`Observer::checkpoint`, where an app saves; wgnerf writes no file): 0 for
    /// neither before the end.
    pub eval_every: u32,
    /// Read the loss back every this many steps (every evaluation is a log point too).
    pub log_every: u32,
    /// Score every held-out view when done.
    pub final_eval: bool,
    /// Stop once this many seconds of training (evaluations excluded, earlier sessions of a
    /// resumed run included) have passed, even before `steps`; the run then ends as usual.
    pub max_seconds: Option<f64>,
}

impl Default for Schedule {
    /// 1000 steps, a log point every 100, no evaluation before the final one.
    fn default() -> Self {
        Schedule::steps(1000)
    }
}

impl Schedule {
    /// `steps` steps, a log point every 100 (and at the end), held-out views scored at the end.
    pub fn steps(steps: u32) -> Self {
        Schedule { steps, eval_every: 0, log_every: 100, final_eval: true, max_seconds: None }
    }

    /// Refuses a `max_seconds` that is not a positive, finite time.
    pub fn validate(&self) -> Result<()> {
        match self.max_seconds {
            Some(m) if !(m.is_finite() && m > 0.0) => {
                Err(Error::setting("max_seconds", format!("{m} must be a positive number of seconds")))
            }
            _ => Ok(()),
        }
    }
}
