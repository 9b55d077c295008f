//! One PE's memory image compiled from its slice: the neuron records, the population table
//! and synapse rows of what reaches it, its source programs and its recording regions.

use super::*;

/// One value for all when every entry is the same (compared bit for bit), else one each.
pub(super) fn compact<T: Copy, K: PartialEq>(values: Vec<T>, key: impl Fn(&T) -> K) -> Values<T> {
    if !values.is_empty() && values.iter().all(|v| key(v) == key(&values[0])) {
        Values::Uniform(values[0])
    } else {
        Values::Each(values)
    }
}

pub(super) fn compile(
    job: &Job,
    slices: &[Slice],
    slice: &Slice,
    options: &MapOptions,
    dram: &mut u64,
) -> Result<PeImage, MapError> {
    let pops = &job.network.populations;
    let pop = &pops[slice.population];
    let n = slice.len() as usize;
    let steps = job.run.steps;
    let range = slice.start as usize..slice.end as usize;
    let on = |p: usize| slices.iter().filter(move |s| s.population == p);

    let body = if pop.model == Model::SpikeSource {
        Body::Sources { programs: programs(job, slice, options)? }
    } else {
        let records: Vec<NeuronRecord> = range.clone().map(|i| NeuronRecord::of(&pop.params, i, slice.start)).collect();
        let mut table = Vec::new();
        for proj in job.network.projections.iter().filter(|p| p.post == pop.name) {
            let pre = job.population_index(&proj.pre).unwrap();
            let pre_size = pops[pre].size;
            for source in on(pre) {
                let key = spike_key(source.pe, 0);
                let entry = |weight: i64, delay: u32, row: Row| TableEntry {
                    key,
                    mask: KEY_PE_MASK,
                    channel: proj.receptor.index() as u8,
                    weight: weight as i32,
                    delay: delay as u8,
                    row,
                };
                let overlaps = source.start < slice.end && slice.start < source.end;
                match &proj.connector {
                    Connector::OneToOne(w) if overlaps => table.push(entry(
                        w.weight,
                        w.delay,
                        Row::OneToOne { offset: source.start as i32 - slice.start as i32 },
                    )),
                    Connector::OneToOne(_) => {}
                    Connector::RingShift(r) => {
                        let shift = r.offset.rem_euclid(pre_size as i64) as u32;
                        let reaches = (source.start..source.end)
                            .map(|j| (j + shift) % pre_size)
                            .any(|g| (slice.start..slice.end).contains(&g));
                        if reaches {
                            table.push(entry(
                                r.weight,
                                r.delay,
                                Row::RingShift {
                                    src_start: source.start,
                                    post_start: slice.start,
                                    pop_size: pre_size,
                                    shift,
                                },
                            ));
                        }
                    }
                    Connector::AllToAll(a) => table.push(entry(
                        a.weight,
                        a.delay,
                        Row::AllToAll {
                            self_offset: source.start as i32 - slice.start as i32,
                            allow_self: a.allow_self,
                        },
                    )),
                    Connector::List(list) => {
                        let mut rows: Vec<Vec<(u8, i32, u8)>> = vec![Vec::new(); source.len() as usize];
                        for s in list.iter().filter(|s| {
                            (source.start..source.end).contains(&s.pre) && (slice.start..slice.end).contains(&s.post)
                        }) {
                            rows[(s.pre - source.start) as usize].push((
                                (s.post - slice.start) as u8,
                                s.weight as i32,
                                s.delay as u8,
                            ));
                        }
                        if rows.iter().any(|r| !r.is_empty()) {
                            table.push(entry(0, 0, Row::List { format: proj.weights, rows }));
                        }
                    }
                }
            }
        }
        // The PE program finds a spike's entries by binary search on the source PE's key.
        table.sort_by_key(|entry: &TableEntry| entry.key);
        let currents = currents(job, slice);
        Body::Neurons { model: pop.model, params: compact(records, NeuronRecord::bits), table, currents }
    };

    Ok(PeImage {
        pe: slice.pe,
        neurons: n as u16,
        steps,
        routing_key: spike_key(slice.pe, 0),
        body: body.into(),
        recording: recording(job, slice, dram),
    })
}

/// The currents injected into `slice`'s neurons, each with the local neurons it reaches (MODEL.md
/// §6b); `None` where the population has none. Every PE of a population with currents has its
/// list, empty where none reaches it: its bias in force is still the flushed sum.
pub(super) fn currents(job: &Job, slice: &Slice) -> Option<Vec<Current>> {
    let pop = &job.network.populations[slice.population];
    let injections: Vec<&CurrentInjection> = job.currents.iter().filter(|c| c.population == pop.name).collect();
    if injections.is_empty() {
        return None;
    }
    let range = slice.start..slice.end;
    let local = |i: u32| (i - slice.start) as u8;
    let currents = injections
        .into_iter()
        .filter_map(|injection| {
            let targets: Vec<u8> = match &injection.neurons {
                Some(neurons) => neurons.iter().filter(|i| range.contains(i)).map(|&i| local(i)).collect(),
                None => range.clone().map(local).collect(),
            };
            let source = match &injection.source {
                s2_proto::CurrentSource::Steps(changes) => {
                    CurrentSource::Steps(changes.iter().map(|c| (c.step, c.amplitude)).collect())
                }
                s2_proto::CurrentSource::Sine(s) => CurrentSource::Sine {
                    amplitude: s.amplitude,
                    offset: s.offset,
                    frequency: s.frequency,
                    phase: s.phase,
                    start: s.start,
                    stop: s.stop.unwrap_or(u32::MAX),
                },
                s2_proto::CurrentSource::Noise(n) => CurrentSource::Noise {
                    mean: n.mean,
                    stdev: n.stdev,
                    seed: n.seed,
                    interval: n.interval,
                    start: n.start,
                    stop: n.stop.unwrap_or(u32::MAX),
                    first: slice.start,
                },
            };
            (!targets.is_empty()).then_some(Current { targets, source })
        })
        .collect();
    Some(currents)
}

/// What `slice` records and where in DRAM: the next free addresses from `dram` on.
pub(super) fn recording(job: &Job, slice: &Slice, dram: &mut u64) -> Recording {
    let pop = &job.network.populations[slice.population];
    let (n, steps) = (slice.len() as usize, job.run.steps as u64);
    let voltages: Vec<u8> = match &pop.record.voltages {
        VoltageRecord::None => Vec::new(),
        VoltageRecord::All => (0..n as u8).collect(),
        VoltageRecord::Neurons(list) => {
            list.iter().filter(|&&i| (slice.start..slice.end).contains(&i)).map(|&i| (i - slice.start) as u8).collect()
        }
    };
    let mut recording =
        Recording { spikes: pop.record.spikes, voltages, spike_address: 0, voltage_address: 0, count_address: 0 };
    recording.count_address = *dram;
    *dram += 8;
    if recording.spikes {
        recording.spike_address = *dram;
        *dram += Recording::spike_bytes_per_tick(n) * steps;
    }
    if !recording.voltages.is_empty() {
        recording.voltage_address = *dram;
        *dram += 4 * recording.voltages.len() as u64 * steps;
    }
    recording
}

/// The source programs of one source slice.
pub(super) fn programs(job: &Job, slice: &Slice, options: &MapOptions) -> Result<Vec<Program>, MapError> {
    let pop = &job.network.populations[slice.population];
    let steps = job.run.steps;
    let range = slice.start..slice.end;
    let local = |i: u32| (i - slice.start) as usize;
    let mut stored: Vec<u32> = Vec::new();
    let mut programs = Vec::new();
    let store = |stored: &mut Vec<u32>, step: u32, neuron: u32| stored.push(step << 8 | (neuron - slice.start));
    if steps >= 1 << 24 {
        return Err(MapError::TooManySteps { population: pop.name.clone(), steps });
    }
    let generators = job.stimulus.iter().filter(|s| s.population == pop.name).flat_map(|s| &s.generators);
    for generator in generators {
        let procedural = options.stimulus == StimulusMode::Procedural;
        match generator {
            Generator::Times(list) => {
                for nt in list.iter().filter(|nt| range.contains(&nt.neuron)) {
                    nt.steps.iter().filter(|&&s| s < steps).for_each(|&s| store(&mut stored, s, nt.neuron));
                }
            }
            Generator::Periodic(_) | Generator::Schedule(_) => {
                let segments: Vec<(u32, u32, &s2_proto::PerNeuron<u32>, &s2_proto::PerNeuron<u32>)> = match generator {
                    Generator::Periodic(p) => vec![(p.start, p.stop.unwrap_or(u32::MAX), &p.isi, &p.phase)],
                    Generator::Schedule(segments) => {
                        segments.iter().map(|s| (s.from, s.to, &s.isi, &s.phase)).collect()
                    }
                    _ => unreachable!(),
                };
                if procedural {
                    programs.push(Program::Periodic(
                        segments
                            .iter()
                            .map(|&(from, to, isi, phase)| {
                                let each = |v: &s2_proto::PerNeuron<u32>| {
                                    compact(range.clone().map(|i| v.get(i as usize)).collect(), |x| *x)
                                };
                                (from, to, each(isi), each(phase))
                            })
                            .collect(),
                    ));
                } else {
                    for step in 0..steps {
                        for i in range.clone() {
                            let fires = segments.iter().any(|&(from, to, isi, phase)| {
                                periodic_fires(step, from, to, isi.get(i as usize), phase.get(i as usize))
                            });
                            if fires {
                                store(&mut stored, step, i);
                            }
                        }
                    }
                }
            }
            Generator::Poisson(_) | Generator::PoissonRefractory(_) => {
                let (p, refractory) = match generator {
                    Generator::Poisson(p) => (p.clone(), None),
                    Generator::PoissonRefractory(r) => (r.draws(), Some(&r.refractory)),
                    _ => unreachable!(),
                };
                let stop = p.stop.unwrap_or(u32::MAX);
                let thresholds: Vec<u64> = range.clone().map(|i| poisson_threshold(p.p.get(i as usize))).collect();
                let dead: Option<Vec<u32>> = refractory.map(|r| range.clone().map(|i| r.get(i as usize)).collect());
                if procedural {
                    programs.push(Program::Poisson {
                        seed: p.seed,
                        start: p.start,
                        stop,
                        first: slice.start,
                        thresholds: compact(thresholds, |x| *x),
                        refractory: dead.map(|d| compact(d, |x| *x)),
                    });
                } else {
                    let mut ready = vec![0u32; range.len()];
                    for step in p.start..stop.min(steps) {
                        for i in range.clone() {
                            let (threshold, k) = (thresholds[local(i)], local(i));
                            let fires = match &dead {
                                Some(d) => poisson_fires_after(p.seed, i, step, threshold, d[k], &mut ready[k]),
                                None => poisson_fires(p.seed, i, step, threshold),
                            };
                            if fires {
                                store(&mut stored, step, i);
                            }
                        }
                    }
                }
            }
        }
    }
    stored.sort_unstable();
    stored.dedup();
    if !stored.is_empty() {
        programs.insert(0, Program::Stored(stored));
    }
    Ok(programs)
}
