//! Results of a run: spike events in streamable batches, voltage traces and a summary.

use serde::{Deserialize, Serialize};

/// One spike: neuron `neuron` of population number `population` (index into
/// [`RunResult::populations`]) fired at `step`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
pub struct SpikeEvent {
    /// Step at which the neuron fired.
    pub step: u32,
    /// Index of the population in network order.
    pub population: u32,
    /// Index of the neuron within its population.
    pub neuron: u32,
}

/// The spikes of the steps `[step_start, step_end)`, ordered by (step, population, neuron).
/// Batches carry consecutive sequence numbers from 0 so that a subscriber can detect loss.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
pub struct SpikeBatch {
    /// Sequence number of the batch: 0, 1, 2, … without gaps.
    pub seq: u64,
    /// First step covered (inclusive).
    pub step_start: u32,
    /// End of the steps covered (exclusive): `run.batch_steps` after `step_start`, or the end of the run.
    pub step_end: u32,
    /// The spikes of those steps, ordered by (step, population, neuron).
    pub spikes: Vec<SpikeEvent>,
}

/// Cuts a run's spikes into [`SpikeBatch`]es of `batch_steps` steps (the last one may be
/// shorter), numbered from 0: the one batching rule of the engines, the board's readout and its
/// live output.
#[derive(Debug, Clone)]
pub struct Batcher {
    batch_steps: u32,
    steps: u32,
    current: SpikeBatch,
}

impl Batcher {
    /// Batches of `batch_steps` steps (at least 1) over a run of `steps` steps.
    pub fn new(batch_steps: u32, steps: u32) -> Batcher {
        Batcher {
            batch_steps: batch_steps.max(1),
            steps,
            current: SpikeBatch { seq: 0, step_start: 0, step_end: 0, spikes: Vec::new() },
        }
    }

    /// The spikes of the step under way, to push onto in (population, neuron) order.
    pub fn spikes(&mut self) -> &mut Vec<SpikeEvent> {
        &mut self.current.spikes
    }

    /// Step `step` is done: the batch it completes, if it completes one.
    pub fn end_step(&mut self, step: u32) -> Option<SpikeBatch> {
        let end = step + 1;
        if !end.is_multiple_of(self.batch_steps) && end != self.steps {
            return None;
        }
        self.current.step_end = end;
        let next = SpikeBatch { seq: self.current.seq + 1, step_start: end, step_end: end, spikes: Vec::new() };
        Some(std::mem::replace(&mut self.current, next))
    }
}

/// Membrane voltage of one neuron after each step's update (and reset).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
pub struct VoltageTrace {
    /// Name of the neuron's population.
    pub population: String,
    /// Index of the neuron within its population.
    pub neuron: u32,
    /// `V` at the end of each step, one value per step from step 0. In JSON, non-finite values
    /// are strings of their bit pattern (`"0x7f800000"` for +∞; see [`crate::exact_f32`]).
    #[serde(with = "crate::exact_f32")]
    #[cfg_attr(feature = "openapi", schema(value_type = Vec<crate::exact_f32::JsonF32>))]
    pub values: Vec<f32>,
}

impl VoltageTrace {
    /// The bit patterns of the values: what bit-exactness is judged on.
    pub fn bits(&self) -> Vec<u32> {
        self.values.iter().map(|v| v.to_bits()).collect()
    }
}

/// How many spikes one population fired during a run.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
pub struct PopulationCount {
    /// Name of the population.
    pub population: String,
    /// Spikes over the whole run, recorded or not.
    pub spikes: u64,
}

/// What a run did and how long it took.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
pub struct RunSummary {
    /// Name of the engine that ran the job, e.g. `reference`, `fast` or `board`.
    pub engine: String,
    /// Steps run.
    pub steps: u32,
    /// Spikes per population, in network order.
    pub spike_counts: Vec<PopulationCount>,
    /// Spikes of all populations together.
    pub total_spikes: u64,
    /// Wall time of the engine's stepping alone, without building or writing results.
    pub engine_wall_s: f64,
    /// Engine wall time per step, in µs (0 where it was not measured).
    pub us_per_step: f64,
    /// Steps per second of engine wall time (0 where it was not measured).
    pub steps_per_s: f64,
}

/// Everything a run produced.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
pub struct RunResult {
    /// Version of the format, `FORMAT_VERSION`.
    pub format: u32,
    /// The job's `name`.
    pub job_name: String,
    /// Population names in network order; spike events refer to them by index.
    pub populations: Vec<String>,
    /// Neurons per population, in the same order.
    pub sizes: Vec<u32>,
    /// The spike batches, in sequence order.
    pub batches: Vec<SpikeBatch>,
    /// The recorded membrane voltages, one trace per recorded neuron.
    pub voltages: Vec<VoltageTrace>,
    /// What the run did and how long it took.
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
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[serde(tag = "type", rename_all = "snake_case")]
pub enum StreamRecord {
    /// The first line: the result's format, job name and populations.
    Header {
        /// Version of the format, `FORMAT_VERSION`.
        format: u32,
        /// The job's `name`.
        job_name: String,
        /// Population names in network order; spike events refer to them by index.
        populations: Vec<String>,
        /// Neurons per population, in the same order.
        sizes: Vec<u32>,
    },
    /// One spike batch; batches follow in sequence order.
    Batch(SpikeBatch),
    /// One recorded voltage trace.
    Voltage(VoltageTrace),
    /// The last line: the run summary.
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

    /// The result as newline-delimited JSON: one line per record of [`RunResult::records`], the
    /// format of `s2 run --format ndjson` and of results asked for as `application/x-ndjson`.
    pub fn write_ndjson(&self, mut out: impl std::io::Write) -> std::io::Result<()> {
        for record in self.records() {
            serde_json::to_writer(&mut out, &record)?;
            out.write_all(b"\n")?;
        }
        Ok(())
    }

    /// The result a stream of records holds (the inverse of [`RunResult::records`]): a header
    /// first, a summary last, batches and voltages between.
    pub fn from_records(records: impl IntoIterator<Item = StreamRecord>) -> Result<RunResult, RecordsError> {
        let mut records = records.into_iter();
        let Some(StreamRecord::Header { format, job_name, populations, sizes }) = records.next() else {
            return Err(RecordsError::NoHeader);
        };
        let (mut batches, mut voltages) = (Vec::new(), Vec::new());
        for record in records {
            match record {
                StreamRecord::Header { .. } => return Err(RecordsError::SecondHeader),
                StreamRecord::Batch(batch) => batches.push(batch),
                StreamRecord::Voltage(trace) => voltages.push(trace),
                StreamRecord::Summary(summary) => {
                    return Ok(RunResult { format, job_name, populations, sizes, batches, voltages, summary })
                }
            }
        }
        Err(RecordsError::NoSummary)
    }
}

/// Why a stream of records is not a whole result.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum RecordsError {
    /// The first record is not the header.
    #[error("the stream does not start with its header record")]
    NoHeader,
    /// A header came after the first record.
    #[error("a second header record")]
    SecondHeader,
    /// The stream ended before its summary record (cut short?).
    #[error("the stream ends without its summary record")]
    NoSummary,
}

#[cfg(test)]
mod batcher_tests {
    use super::*;

    #[test]
    fn a_result_comes_back_whole_from_its_records_and_a_cut_stream_is_an_error() {
        let result = RunResult {
            format: crate::FORMAT_VERSION,
            job_name: "j".into(),
            populations: vec!["p".into()],
            sizes: vec![3],
            batches: vec![SpikeBatch {
                seq: 0,
                step_start: 0,
                step_end: 2,
                spikes: vec![SpikeEvent { step: 1, population: 0, neuron: 2 }],
            }],
            voltages: vec![VoltageTrace { population: "p".into(), neuron: 1, values: vec![0.5, -0.0] }],
            summary: RunSummary {
                engine: "fast".into(),
                steps: 2,
                spike_counts: vec![PopulationCount { population: "p".into(), spikes: 1 }],
                total_spikes: 1,
                engine_wall_s: 0.0,
                us_per_step: 0.0,
                steps_per_s: 0.0,
            },
        };
        let records: Vec<StreamRecord> = result.records().collect();
        assert_eq!(RunResult::from_records(records.clone()), Ok(result));
        assert_eq!(RunResult::from_records(records[..records.len() - 1].to_vec()), Err(RecordsError::NoSummary));
        assert_eq!(RunResult::from_records(records[1..].to_vec()), Err(RecordsError::NoHeader));
    }

    #[test]
    fn batches_cover_the_run_in_order_and_the_last_one_may_be_short() {
        let mut batcher = Batcher::new(4, 10);
        let mut batches = Vec::new();
        for step in 0..10 {
            batcher.spikes().push(SpikeEvent { step, population: 0, neuron: step });
            batches.extend(batcher.end_step(step));
        }
        let spans: Vec<(u64, u32, u32, usize)> =
            batches.iter().map(|b| (b.seq, b.step_start, b.step_end, b.spikes.len())).collect();
        assert_eq!(spans, [(0, 0, 4, 4), (1, 4, 8, 4), (2, 8, 10, 2)]);
    }
}
