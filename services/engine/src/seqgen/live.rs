//! Live control of a sequence generator: high-level messages (direction, speed, radius) turned
//! into generator updates of its drive populations through the design's tuning curves, and the
//! running decode of its spikes into the polar state (active node, phi, r).

use super::{
    check_radius, check_speed, drive_trains, names, speed_for_dwell, tuning_curves, CurvePoint, SeqGenError,
    SeqGenParams,
};
use s2_proto::live::{
    EngineInput, PolarState, Radius, SeqGenControl, SeqGenDirection, SeqGenSpec, SetGenerators, Speed,
};
use s2_proto::{Generator, Job, PerNeuron, Periodic, SpikeBatch};

/// Steps the tuning curves are measured over when a live job starts.
const CURVE_STEPS: u32 = 3000;

/// What the drives of a live sequence generator are doing, and the curves to retarget them.
#[derive(Debug, Clone)]
pub struct LiveControl {
    nodes: u32,
    direction: SeqGenDirection,
    speed_isi: f64,
    radius_isi: PerNeuron<u32>,
    curves: Vec<CurvePoint>,
}

/// The ISI of the first periodic generator of `population` in `job`, if any.
fn drive_isi(job: &Job, population: &str) -> Option<PerNeuron<u32>> {
    drive_generators(job, population).find_map(|g| match g {
        Generator::Periodic(p) => Some(p.isi.clone()),
        Generator::Schedule(segments) => segments.first().map(|s| s.isi.clone()),
        _ => None,
    })
}

fn drive_generators<'a>(job: &'a Job, population: &'a str) -> impl Iterator<Item = &'a Generator> {
    job.stimulus.iter().filter(move |s| s.population == population).flat_map(|s| &s.generators)
}

/// The mean ISI of a rotation drive of `job` (of its first node): the trains of a fractional
/// ISI ([`drive_trains`]) have a period of four ISIs.
fn rotation_speed(job: &Job, population: &str) -> Option<f64> {
    let trains = drive_generators(job, population).count().max(1) as f64;
    drive_isi(job, population).map(|isi| isi.values().next().unwrap_or(20) as f64 / trains)
}

impl LiveControl {
    /// Measure the tuning curves of `spec` and read the drives' starting state from `job`.
    pub fn new(spec: &SeqGenSpec, job: &Job) -> Result<LiveControl, SeqGenError> {
        let params = SeqGenParams { design: spec.clone(), steps: CURVE_STEPS, ..SeqGenParams::default() };
        let curves = tuning_curves(&params)?;
        let ascending = rotation_speed(job, names::ASCENDING_DRIVE);
        let descending = rotation_speed(job, names::DESCENDING_DRIVE);
        let (direction, speed_isi) = match (ascending, descending) {
            (Some(isi), _) => (SeqGenDirection::Ascending, isi),
            (None, Some(isi)) => (SeqGenDirection::Descending, isi),
            (None, None) => (SeqGenDirection::Hold, 20.0),
        };
        Ok(LiveControl {
            nodes: spec.nodes,
            direction,
            speed_isi,
            radius_isi: drive_isi(job, names::READOUT_DRIVE).unwrap_or(PerNeuron::Scalar(10)),
            curves,
        })
    }

    /// The largest readout rate the design reaches.
    fn max_rate(&self) -> f64 {
        self.curves.iter().filter_map(|c| c.readout_rate).fold(0.0, f64::max)
    }

    /// The readout-drive ISI whose rate relative to the largest is nearest to `r`.
    fn isi_for_radius(&self, r: f64) -> u32 {
        let max = self.max_rate();
        self.curves
            .iter()
            .filter_map(|c| c.readout_rate.map(|rate| (c.isi, (rate / max - r).abs())))
            .min_by(|a, b| a.1.total_cmp(&b.1))
            .map_or(10, |(isi, _)| isi)
    }

    /// The generator updates that make `control` true from `step` on; a speed the design cannot
    /// reach (a dwell outside its tuning curve, an ISI faster than its weights are made for) is
    /// refused, and the control changes nothing.
    pub fn translate(&mut self, step: u32, control: &SeqGenControl) -> Result<Vec<EngineInput>, SeqGenError> {
        let periodic = |isi: PerNeuron<u32>, phase: PerNeuron<u32>| {
            Generator::Periodic(Periodic { isi, phase, start: step, stop: None })
        };
        let speed_isi = match control.speed {
            Some(Speed::Isi(isi)) => {
                check_speed("speed", isi as f64)?;
                isi as f64
            }
            Some(Speed::DwellSteps(dwell)) => speed_for_dwell(&self.curves, dwell)?,
            None => self.speed_isi,
        };
        let mut inputs = Vec::new();
        let drive_changed = control.direction.is_some() || control.speed.is_some();
        if let Some(direction) = control.direction {
            self.direction = direction;
        }
        self.speed_isi = speed_isi;
        if drive_changed {
            let drive = |wanted: SeqGenDirection| {
                if self.direction == wanted {
                    let trains = drive_trains(&PerNeuron::Scalar(self.speed_isi));
                    trains.into_iter().map(|(isi, phase)| periodic(isi, phase)).collect()
                } else {
                    Vec::new()
                }
            };
            inputs.push(EngineInput::SetGenerators(SetGenerators {
                population: names::ASCENDING_DRIVE.into(),
                generators: drive(SeqGenDirection::Ascending),
            }));
            inputs.push(EngineInput::SetGenerators(SetGenerators {
                population: names::DESCENDING_DRIVE.into(),
                generators: drive(SeqGenDirection::Descending),
            }));
        }
        if let Some(radius) = &control.radius {
            self.radius_isi = match radius {
                Radius::Isi(isi) => {
                    for value in isi.values() {
                        check_radius("radius", value)?;
                    }
                    isi.clone()
                }
                Radius::Relative(PerNeuron::Scalar(r)) => PerNeuron::Scalar(self.isi_for_radius(*r)),
                Radius::Relative(PerNeuron::Each(rs)) => PerNeuron::Each(
                    (0..self.nodes as usize).map(|k| self.isi_for_radius(rs.get(k).copied().unwrap_or(1.0))).collect(),
                ),
            };
            inputs.push(EngineInput::SetGenerators(SetGenerators {
                population: names::READOUT_DRIVE.into(),
                generators: vec![periodic(self.radius_isi.clone(), PerNeuron::Scalar(0))],
            }));
        }
        Ok(inputs)
    }

    /// A decoder of this design's spikes into polar states.
    pub fn decoder(&self, job: &Job) -> PolarDecoder {
        PolarDecoder {
            wta: job.population_index(names::WTA).map(|p| p as u32),
            readout: job.population_index(names::READOUT).map(|p| p as u32),
            nodes: self.nodes,
            max_rate: self.max_rate().max(f64::MIN_POSITIVE),
            active: None,
            dwell_start: 0,
            readout_spikes: 0,
            previous_r: 0.0,
            seq: 0,
        }
    }
}

/// Follows the active node and its readout rate through the spike batches of a run.
#[derive(Debug, Clone)]
pub struct PolarDecoder {
    wta: Option<u32>,
    readout: Option<u32>,
    nodes: u32,
    max_rate: f64,
    active: Option<u32>,
    dwell_start: u32,
    readout_spikes: u64,
    /// The radius over the last complete dwell, reported while a new dwell is too young.
    previous_r: f64,
    seq: u64,
}

/// Steps a dwell must last before its own readout rate stands for the radius.
const MIN_DWELL_FOR_RATE: u32 = 20;

impl PolarDecoder {
    /// The polar state at the end of `batch`, once some WTA node has fired.
    pub fn observe(&mut self, batch: &SpikeBatch) -> Option<PolarState> {
        for spike in &batch.spikes {
            if Some(spike.population) == self.wta && self.active != Some(spike.neuron) {
                if self.active.is_some() {
                    self.previous_r = self.rate(spike.step);
                }
                self.active = Some(spike.neuron);
                self.dwell_start = spike.step;
                self.readout_spikes = 0;
            } else if Some(spike.population) == self.readout && self.active == Some(spike.neuron) {
                self.readout_spikes += 1;
            }
        }
        let node = self.active?;
        let young = batch.step_end.saturating_sub(self.dwell_start) < MIN_DWELL_FOR_RATE;
        let state = PolarState {
            seq: self.seq,
            step: batch.step_end,
            node,
            phi: std::f64::consts::TAU * node as f64 / self.nodes as f64,
            r: if young { self.previous_r } else { self.rate(batch.step_end) },
        };
        self.seq += 1;
        Some(state)
    }

    /// The active node's readout rate from its dwell's start to `until`, over the largest.
    fn rate(&self, until: u32) -> f64 {
        let dwell = until.saturating_sub(self.dwell_start).max(1);
        (self.readout_spikes as f64 / dwell as f64 / self.max_rate).min(1.0)
    }
}
