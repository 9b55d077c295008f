//! The board crate's integration tests: mapper, host, transceiver and emulator together, and the
//! PE program on the emulated Cortex-M4F. One test binary, one module per concern.

mod board_chips;
mod board_live;
mod board_path;
mod firmware_m4;
mod image_cache;
