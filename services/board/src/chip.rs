//! The SpiNNaker2 chip as the board path models it. Both the host (mapper, loader) and the
//! emulator use these numbers, so a job that maps here would map on the chip's limits.

/// Processing elements on one chip: 38 quad-PEs (QPEs) of 4.
pub const PES_TOTAL: usize = 152;
/// PEs in one quad-PE (QPE).
pub const PES_PER_QPE: usize = 4;
/// PEs the host API lets applications use (the rest run the chip's own services).
pub const PES_USER: usize = 148;

/// SRAM per PE available to an application's data: parameters, state, synapse rows, tables,
/// stored stimulus. Source: the seed paper ("about 92 KB of SRAM per PE shared by parameters,
/// state and synapses"); a PE has 128 KiB in all, the rest holds the runtime's code and stack.
pub const SRAM_BYTES_PER_PE: usize = 92 * 1024;

/// DRAM on the board, used for recordings.
pub const DRAM_BYTES: u64 = 2 << 30;

/// The runtime addresses a neuron within its PE by an 8-bit index.
pub const MAX_NEURONS_PER_PE_HARD: u32 = 256;
/// The default cap of neurons per PE, as in py-spinnaker2.
pub const MAX_NEURONS_PER_PE: u32 = 250;

/// Multicast keys: the PE index above, the neuron index in the low 8 bits.
pub const fn spike_key(pe: u16, neuron: u8) -> u32 {
    ((pe as u32) << 8) | neuron as u32
}

/// Routing-table mask that matches a multicast key's PE part (every bit above the low 8 neuron bits).
pub const KEY_PE_MASK: u32 = !0xFF;
