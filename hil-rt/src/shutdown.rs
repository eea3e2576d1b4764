//! Ctrl-C / SIGTERM handling: the signal only sets a flag that the tick loop polls.
//!
//! The handler itself does nothing but an atomic store (async-signal-safe, via
//! `signal-hook`), so the loop decides when to stop and still flushes its report and logs.

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};

/// A flag raised by SIGINT or SIGTERM (or by hand).
#[derive(Clone, Debug, Default)]
pub struct ShutdownFlag {
    raised: Arc<AtomicBool>,
}

/// Errors of signal registration.
#[derive(Debug, thiserror::Error)]
#[error("cannot register the {signal} handler: {source}")]
pub struct SignalError {
    signal: &'static str,
    source: std::io::Error,
}

impl ShutdownFlag {
    /// A flag that is not raised and not connected to any signal.
    pub fn new() -> Self {
        Self::default()
    }

    /// A flag raised by SIGINT and SIGTERM.
    pub fn from_signals() -> Result<Self, SignalError> {
        let flag = Self::new();
        for (signal, name) in [
            (signal_hook::consts::SIGINT, "SIGINT"),
            (signal_hook::consts::SIGTERM, "SIGTERM"),
        ] {
            signal_hook::flag::register(signal, Arc::clone(&flag.raised)).map_err(|source| {
                SignalError {
                    signal: name,
                    source,
                }
            })?;
        }
        Ok(flag)
    }

    /// Whether a stop was requested.
    pub fn is_raised(&self) -> bool {
        self.raised.load(Ordering::Relaxed)
    }

    /// Requests a stop.
    pub fn raise(&self) {
        self.raised.store(true, Ordering::Relaxed);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sigterm_raises_the_flag() {
        let flag = ShutdownFlag::from_signals().unwrap();
        assert!(!flag.is_raised());
        // SAFETY: sending a signal to our own process; the handler only sets an atomic.
        let rc = unsafe { libc::kill(libc::getpid(), libc::SIGTERM) };
        assert_eq!(rc, 0);
        let mut waited = 0;
        while !flag.is_raised() && waited < 1000 {
            std::thread::sleep(std::time::Duration::from_millis(1));
            waited += 1;
        }
        assert!(flag.is_raised());
    }
}
