//! SIGINT and SIGTERM in every phase. The first asks the tool to stop where it can keep its
//! work (train: after the current step, with a checkpoint); a watchdog ends the process
//! `GRACE` later wherever it is (a GPU submission or a pipeline compile cannot
//! be interrupted); a second signal ends it at once. Checkpoints are written to a temporary
//! file and renamed, so none of these endings loses the last one.

use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
use std::sync::Arc;
use std::time::Duration;

use signal_hook::consts::{SIGINT, SIGTERM};
use wgnerf::{Error, Result};

/// How long a signalled process may take to stop on its own: schedulers wait 30 s before
/// SIGKILL, users far less.
pub const GRACE: Duration = Duration::from_secs(4);

/// What runs before a signal ends the process (`Signals::before_exit`).
type Hook = Arc<std::sync::Mutex<Option<Box<dyn Fn() + Send>>>>;

pub struct Signals {
    which: Arc<AtomicUsize>,
    ending: &'static str,
    hook: Hook,
}

impl Signals {
    /// Handles SIGINT and SIGTERM; `ending` says what a forced end keeps ("the last
    /// checkpoint is kept").
    pub fn install(ending: &'static str) -> Result<Self> {
        Self::install_with_grace(ending, GRACE)
    }

    /// For tools with nothing to keep (bench, the viewer): the first signal ends the process
    /// at once, wherever it is.
    pub fn install_immediate(ending: &'static str) -> Result<Self> {
        Self::install_with_grace(ending, Duration::ZERO)
    }

    fn install_with_grace(ending: &'static str, grace: Duration) -> Result<Self> {
        let stopping = Arc::new(AtomicBool::new(false));
        let which = Arc::new(AtomicUsize::new(0));
        for sig in [SIGINT, SIGTERM] {
            let err = |e: std::io::Error| Error::config(format!("cannot handle signal {sig}: {e}"));
            // The order matters: the shutdown checks the flag before this signal sets it.
            signal_hook::flag::register_conditional_shutdown(sig, 128 + sig, stopping.clone())
                .map_err(err)?;
            signal_hook::flag::register(sig, stopping.clone()).map_err(err)?;
            signal_hook::flag::register_usize(sig, which.clone(), sig as usize).map_err(err)?;
        }
        let seen = which.clone();
        let hook: Hook = Default::default();
        let last = hook.clone();
        std::thread::Builder::new()
            .name("signal watchdog".into())
            .spawn(move || loop {
                let sig = seen.load(Ordering::SeqCst) as i32;
                if sig != 0 {
                    std::thread::sleep(grace);
                    if grace.is_zero() {
                        eprintln!("{}: stopped ({ending})", name(sig));
                    } else {
                        eprintln!(
                            "{}: not stopped within {} s; exiting ({ending})",
                            name(sig),
                            grace.as_secs()
                        );
                    }
                    run_hook(&last);
                    std::process::exit(128 + sig);
                }
                std::thread::sleep(Duration::from_millis(50));
            })
            .map_err(|e| Error::config(format!("cannot start the signal watchdog: {e}")))?;
        Ok(Signals { which, ending, hook })
    }

    /// Runs `f` before a signal ends the process, here or in the watchdog (`prepare` records
    /// the files it wrote).
    pub fn before_exit(&self, f: impl Fn() + Send + 'static) {
        *self.hook.lock().unwrap_or_else(|p| p.into_inner()) = Some(Box::new(f));
    }

    /// Ends the process with 128 + `sig`, after the `before_exit` hook.
    pub fn exit(&self, sig: i32) -> ! {
        run_hook(&self.hook);
        std::process::exit(128 + sig)
    }

    /// Ends the process with 128 + the signal if one was received, within a unit of work that
    /// is then dropped (a view `render` has not written yet, a held-out view the final
    /// scoring has not scored): what is kept was written before.
    pub fn exit_if_received(&self) {
        if let Some(sig) = self.received() {
            eprintln!("{}: stopped ({})", name(sig), self.ending);
            self.exit(sig);
        }
    }

    /// The signal received, if any.
    pub fn received(&self) -> Option<i32> {
        match self.which.load(Ordering::SeqCst) {
            0 => None,
            s => Some(s as i32),
        }
    }
}

fn run_hook(hook: &Hook) {
    if let Some(f) = hook.lock().unwrap_or_else(|p| p.into_inner()).as_ref() {
        f();
    }
}

/// `SIGTERM` or `SIGINT`.
pub fn name(sig: i32) -> &'static str {
    if sig == SIGTERM {
        "SIGTERM"
    } else {
        "SIGINT"
    }
}
