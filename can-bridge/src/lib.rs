//! can-bridge: the SocketCAN bridge that will emulate the actuator ECU bus (DBC-described
//! frames with an E2E alive counter and CRC, tested on vcan inside a small VM).
//!
//! Not implemented yet: this crate only reserves its place in the workspace until its issue
//! is taken up. Nothing in the workspace depends on it.
