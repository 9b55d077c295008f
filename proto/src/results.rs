//! Results of a run: spike events in streamable batches, voltage traces and a summary.

use serde::{Deserialize, Serialize};

/// One spike: neuron `neuron` of population number `population` (index into
/// [`RunResult::populations`]) fired at `step`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize)]
pub struct SpikeEvent {
    pub step: u32,
    pub population: u32,
    pub neuron: u32,
}

/// The spikes of the steps `[step_start, step_end)`, ordered by (step, population, neuron).
/// Batches carry consecutive sequence numbers from 0 so that a subscriber can detect loss.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct SpikeBatch {
    pub seq: u64,
    pub step_start: u32,
    pub step_end: u32,
    pub spikes: Vec<SpikeEvent>,
}

/// Membrane voltage of one neuron after each step's update (and reset).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct VoltageTrace {
    pub population: String,
    pub neuron: u32,
    pub values: Vec<f32>,
}

impl VoltageTrace {
    /// The bit patterns of the values: what bit-exactness is judged on.
    pub fn bits(&self) -> Vec<u32> {
        self.values.iter().map(|v| v.to_bits()).collect()
    }
}

#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct PopulationCount {
    pub population: String,
    pub spikes: u64,
}

/// What a run did and how long it took.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RunSummary {
    pub engine: String,
    pub steps: u32,
    pub spike_counts: Vec<PopulationCount>,
    pub total_spikes: u64,
    /// Wall time of the engine's stepping alone, without building or writing results.
    pub engine_wall_s: f64,
    pub us_per_step: f64,
    pub steps_per_s: f64,
}

/// Everything a run produced.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RunResult {
    pub format: u32,
    pub job_name: String,
    /// Population names in network order; spike events refer to them by index.
    pub populations: Vec<String>,
    /// Neurons per population, in the same order.
    pub sizes: Vec<u32>,
    pub batches: Vec<SpikeBatch>,
    pub voltages: Vec<VoltageTrace>,
    pub summary: RunSummary,
}

impl RunResult {
    /// All spikes in order, across batches.
    pub fn spikes(&self) -> impl Iterator<Item = &SpikeEvent> {
        self.batches.iter().flat_map(|b| b.spikes.iter())
    }
}

/// One line of a newline-delimited JSON result stream (`s2 run --format ndjson`, HTTP streams):
/// a header, the spike batches in order, the voltage traces, then the summary. JSON only.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "type", rename_all = "snake_case")]
pub enum StreamRecord {
    Header { format: u32, job_name: String, populations: Vec<String>, sizes: Vec<u32> },
    Batch(SpikeBatch),
    Voltage(VoltageTrace),
    Summary(RunSummary),
}

impl RunResult {
    /// The result as a stream of records, in stream order.
    pub fn records(&self) -> impl Iterator<Item = StreamRecord> + '_ {
        let header = StreamRecord::Header {
            format: self.format,
            job_name: self.job_name.clone(),
            populations: self.populations.clone(),
            sizes: self.sizes.clone(),
        };
        std::iter::once(header)
            .chain(self.batches.iter().cloned().map(StreamRecord::Batch))
            .chain(self.voltages.iter().cloned().map(StreamRecord::Voltage))
            .chain(std::iter::once(StreamRecord::Summary(self.summary.clone())))
    }
}
