//! The SpiNNaker2 chip as the board path models it. Both the host (mapper, loader) and the
//! emulator use these numbers, so a job that maps here would map on the chip's limits.

/// Processing elements on one chip: 38 quad-PEs (QPEs) of 4.
pub const PES_TOTAL: usize = 152;
/// PEs in one quad-PE (QPE).
pub const PES_PER_QPE: usize = 4;
/// PEs the host API lets applications use (the rest run the chip's own services).
pub const PES_USER: usize = 148;

/// SRAM of one PE for code and data: 128 KiB (SpiNNaker2 datasheet, version 0.03: "128 Kbytes of
/// local code and data memory" per Cortex-M4F).
pub const SRAM_BYTES_TOTAL: usize = 128 * 1024;

/// What the PE program reserves of its SRAM: its code and constants (the cross-compiled
/// `firmware/s2pe.c` with the C library functions it calls, at most `FIRMWARE_CODE_BYTES`), its
/// stack (`FIRMWARE_STACK_BYTES`), and the rest, 2 KiB, for the runtime and hardware layer of a
/// port.
/// The firmware tests check the ARM build against these numbers.
pub const FIRMWARE_RESERVED_BYTES: usize = 16 * 1024;
/// Most bytes of code and read-only data the cross-compiled PE program may take (one loop per
/// neuron model: 8.2 KB with five, 10.0 KB with eight, then injected currents).
pub const FIRMWARE_CODE_BYTES: usize = 12 * 1024;
/// Most bytes of stack the PE program may use (its deepest call chain: about 640 bytes).
pub const FIRMWARE_STACK_BYTES: usize = 2 * 1024;

/// SRAM per PE for the application's data, the PE's memory image: parameters, state, synapse
/// rows, tables, stored stimulus. The rest of the 128 KiB holds the PE program
/// (`FIRMWARE_RESERVED_BYTES`). (The seed paper's own runtime left "about 92 KB".)
pub const SRAM_BYTES_PER_PE: usize = SRAM_BYTES_TOTAL - FIRMWARE_RESERVED_BYTES;

/// DRAM on the board, used for recordings.
pub const DRAM_BYTES: u64 = 2 << 30;

/// The runtime addresses a neuron within its PE by an 8-bit index.
pub const MAX_NEURONS_PER_PE_HARD: u32 = s2_proto::MAX_NEURONS_PER_PE;
/// The default cap of neurons per PE, as in py-spinnaker2.
pub const MAX_NEURONS_PER_PE: u32 = 250;

/// Multicast keys: the PE index above, the neuron index in the low 8 bits.
pub const fn spike_key(pe: u16, neuron: u8) -> u32 {
    ((pe as u32) << 8) | neuron as u32
}

/// Routing-table mask that matches a multicast key's PE part (every bit above the low 8 neuron bits).
pub const KEY_PE_MASK: u32 = !0xFF;
