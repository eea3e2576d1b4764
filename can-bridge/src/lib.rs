//! can-bridge (being built).
