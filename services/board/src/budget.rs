//! What the PE program costs on the chip's Cortex-M4F, in instructions per operation: the
//! figures `cargo bench -p s2-board --bench budget` measures on QEMU, rounded, and held to it by
//! `tests/integration/firmware_m4.rs`. The mapper gives a chip's spare PEs by them, since the
//! slowest PE sets the chip's tick.

use s2_proto::{Generator, Model};

/// A PE's tick before its neurons: entry, sending its spikes' bookkeeping, recording them.
pub const TICK: u32 = 210;

/// One neuron's update in a tick, by model (a busy neuron: its spikes' resets and sends included).
pub fn neuron_update(model: Model) -> u32 {
    match model {
        Model::Lif | Model::LifGain => 56,
        Model::LifGated => 78,
        Model::Alif => 83,
        Model::Izhikevich => 103,
        Model::LifProb => 100,
        Model::QuboNeuron => 222,
        Model::SpikeSource => 0,
    }
}

/// One source neuron's share of a tick for `generator`'s program (stored spikes cost per spike
/// sent, not per source).
pub fn source(generator: &Generator) -> u32 {
    match generator {
        Generator::Times(_) => 0,
        Generator::Periodic(_) | Generator::Schedule(_) => 24,
        Generator::Poisson(_) | Generator::PoissonRefractory(_) => 94,
    }
}
