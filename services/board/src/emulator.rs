//! The emulated chip: 148 PE SRAMs, a sparse DRAM, and a tick loop in which every active PE
//! interprets its own memory image — parameters, population table, synapse rows, routing,
//! stimulus programs — and records into DRAM. Nothing here sees a job spec.
//! The neuron arithmetic is `s2_proto::model`'s; everything around it is the board's own.

use crate::chip::{DRAM_BYTES, PES_TOTAL, PES_USER, SRAM_BYTES_PER_PE};
use crate::image::{self, Body, ImageError, NeuronRecord, PeImage, Program, Recording, Row};
use s2_proto::model::{self, Membrane, DELAY_SLOTS};
use std::collections::BTreeMap;
use std::sync::atomic::{AtomicBool, AtomicU32, Ordering};
use std::sync::Mutex;
use std::time::{Duration, Instant};

const DRAM_PAGE: u64 = 1 << 16;

/// Why the emulated chip refused a memory access or could not run its images.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ChipError {
    /// A request named a PE outside the user PEs.
    #[error("PE {pe} is not a user PE (0..{PES_USER})")]
    NoSuchPe {
        /// The PE index the request named.
        pe: u16,
    },
    /// An SRAM access (read or write) would end past the PE's `SRAM_BYTES_PER_PE` bytes.
    #[error("SRAM write of {len} bytes at {offset} runs past PE {pe}'s {SRAM_BYTES_PER_PE} bytes")]
    SramOverflow {
        /// The PE whose SRAM was addressed.
        pe: u16,
        /// Byte offset of the access in that PE's SRAM.
        offset: u32,
        /// Length of the access in bytes.
        len: usize,
    },
    /// A DRAM access would end past the board's `DRAM_BYTES` bytes.
    #[error("DRAM access of {len} bytes at {address:#x} runs past the {DRAM_BYTES}-byte DRAM")]
    DramOverflow {
        /// Byte address where the access starts.
        address: u64,
        /// Length of the access in bytes.
        len: usize,
    },
    /// An active PE's SRAM does not hold a valid image.
    #[error("PE {pe}: {error}")]
    Image {
        /// The active PE whose image failed to decode.
        pe: u16,
        /// What the image decoder found wrong.
        error: ImageError,
    },
    /// A PE's routing table sends spikes to a PE that is not active.
    #[error("PE {pe} routes to PE {target}, which is not active")]
    BadRoute {
        /// The PE whose routing table names the target.
        pe: u16,
        /// Index of the inactive destination PE (0..152).
        target: usize,
    },
    /// Two active PEs' timer regions ask for different numbers of ticks.
    #[error("active PEs disagree on the step count ({a} and {b})")]
    StepsDisagree {
        /// Step count of the PEs decoded before the mismatch.
        a: u32,
        /// The different step count of the next PE.
        b: u32,
    },
}

/// Memory of the chip and board.
pub struct Chip {
    sram: Vec<Vec<u8>>,
    dram: BTreeMap<u64, Box<[u8]>>,
    /// Which PEs run at the next `Chip::run`, indexed by PE (0..152); set by the `SetActive` request.
    pub active: Vec<bool>,
}

impl Default for Chip {
    fn default() -> Self {
        Chip {
            sram: (0..PES_USER).map(|_| vec![0; SRAM_BYTES_PER_PE]).collect(),
            dram: BTreeMap::new(),
            active: vec![false; PES_TOTAL],
        }
    }
}

/// Counters the host can poll while a run goes on.
#[derive(Default)]
pub struct Progress {
    /// Ticks completed so far in the current run.
    pub ticks: AtomicU32,
    /// Paced ticks that started only after their slot had passed.
    pub deadline_misses: AtomicU32,
    /// Set by the host's `Stop` request: the run ends before its next tick.
    pub stop: AtomicBool,
}

/// What the host asks of a live run (kept by the board across runs until a reset).
#[derive(Debug, Default)]
pub struct Live {
    /// Spikes to inject: (tick, routing key of a source PE, neuron of that PE).
    pub injections: Vec<(u32, u32, u8)>,
    /// Source PEs whose programs stop: (from tick, routing key).
    pub silenced: Vec<(u32, u32)>,
    /// Where each tick's spikes of recording PEs go.
    pub output: Option<std::net::SocketAddr>,
    /// The tick whose injections the run has taken (None before the first).
    pub current: Option<u32>,
    /// The last tick the host lets the chip run (None: no limit). A host that injects spikes
    /// it makes itself grants ticks only as far as it has sent them, so none arrives late.
    pub granted: Option<u32>,
}

impl Live {
    /// The first tick that has not started: the earliest an input still reaches.
    pub fn next_tick(&self) -> u32 {
        self.current.map_or(0, |current| current + 1)
    }
}

impl Chip {
    fn pe(&self, pe: u16) -> Result<usize, ChipError> {
        ((pe as usize) < PES_USER).then_some(pe as usize).ok_or(ChipError::NoSuchPe { pe })
    }

    /// Write `data` at byte `offset` of PE `pe`'s SRAM; refused for a non-user PE or past the SRAM's end.
    pub fn write_sram(&mut self, pe: u16, offset: u32, data: &[u8]) -> Result<(), ChipError> {
        let index = self.pe(pe)?;
        let end = offset as usize + data.len();
        if end > SRAM_BYTES_PER_PE {
            return Err(ChipError::SramOverflow { pe, offset, len: data.len() });
        }
        self.sram[index][offset as usize..end].copy_from_slice(data);
        Ok(())
    }

    /// Read `len` bytes at byte `offset` of PE `pe`'s SRAM; refused for a non-user PE or past the SRAM's end.
    pub fn read_sram(&self, pe: u16, offset: u32, len: usize) -> Result<Vec<u8>, ChipError> {
        let index = self.pe(pe)?;
        let end = offset as usize + len;
        if end > SRAM_BYTES_PER_PE {
            return Err(ChipError::SramOverflow { pe, offset, len });
        }
        Ok(self.sram[index][offset as usize..end].to_vec())
    }

    fn dram_range(address: u64, len: usize) -> Result<(), ChipError> {
        match address.checked_add(len as u64) {
            Some(end) if end <= DRAM_BYTES => Ok(()),
            _ => Err(ChipError::DramOverflow { address, len }),
        }
    }

    /// Write `data` at byte `address` of the board's DRAM; 64 KiB pages are allocated on first write.
    pub fn write_dram(&mut self, address: u64, data: &[u8]) -> Result<(), ChipError> {
        Self::dram_range(address, data.len())?;
        let mut at = 0;
        while at < data.len() {
            let a = address + at as u64;
            let (page, offset) = (a / DRAM_PAGE, (a % DRAM_PAGE) as usize);
            let n = (DRAM_PAGE as usize - offset).min(data.len() - at);
            let block = self.dram.entry(page).or_insert_with(|| vec![0; DRAM_PAGE as usize].into_boxed_slice());
            block[offset..offset + n].copy_from_slice(&data[at..at + n]);
            at += n;
        }
        Ok(())
    }

    /// Read `len` bytes at byte `address` of the board's DRAM; bytes never written read as zero.
    pub fn read_dram(&self, address: u64, len: usize) -> Result<Vec<u8>, ChipError> {
        Self::dram_range(address, len)?;
        let mut out = vec![0; len];
        let mut at = 0;
        while at < len {
            let a = address + at as u64;
            let (page, offset) = (a / DRAM_PAGE, (a % DRAM_PAGE) as usize);
            let n = (DRAM_PAGE as usize - offset).min(len - at);
            if let Some(block) = self.dram.get(&page) {
                out[at..at + n].copy_from_slice(&block[offset..offset + n]);
            }
            at += n;
        }
        Ok(out)
    }

    /// Start every active PE from its SRAM image and run the ticks its timer region asks for.
    /// `tick_period` paces ticks to wall-clock time (None: free-running).
    pub fn run(
        &mut self,
        tick_period: Option<Duration>,
        progress: &Progress,
        live: &Mutex<Live>,
    ) -> Result<(), ChipError> {
        let mut pes: Vec<PeRuntime> = Vec::new();
        let mut index_of = vec![usize::MAX; PES_TOTAL];
        for pe in (0..PES_USER).filter(|&p| self.active[p]) {
            let image = image::decode(&self.sram[pe]).map_err(|error| ChipError::Image { pe: pe as u16, error })?;
            index_of[pe] = pes.len();
            pes.push(PeRuntime::new(image));
        }
        let steps = pes.iter().map(|p| p.image.steps).try_fold(None, |seen: Option<u32>, s| match seen {
            Some(a) if a != s => Err(ChipError::StepsDisagree { a, b: s }),
            _ => Ok(Some(s)),
        })?;
        for p in &pes {
            for target in (0..PES_TOTAL).filter(|&t| p.image.destinations[t / 32] >> (t % 32) & 1 == 1) {
                if index_of[target] == usize::MAX {
                    return Err(ChipError::BadRoute { pe: p.image.pe, target });
                }
            }
        }
        let by_key: std::collections::HashMap<u32, usize> =
            pes.iter().enumerate().map(|(k, p)| (p.image.routing_key, k)).collect();
        // Live output leaves from a socket of its own, never the protocol's, made only when a
        // host has registered for it (on loopback when the host is local).
        let mut output: Option<std::net::UdpSocket> = None;
        let started = Instant::now();
        let mut fired: Vec<Vec<u8>> = vec![Vec::new(); pes.len()];
        for step in 0..steps.unwrap_or(0) {
            if progress.stop.load(Ordering::Relaxed) {
                break;
            }
            // Wait for the host's grant.
            while live.lock().unwrap().granted.is_some_and(|g| step > g) {
                if progress.stop.load(Ordering::Relaxed) {
                    return Ok(());
                }
                std::thread::sleep(Duration::from_micros(50));
            }
            // A tick that starts only after its slot has passed — held at the grant or behind
            // the clock — misses its deadline (the CPU twin counts late ticks alike).
            if tick_period.is_some_and(|period| started.elapsed() > period * (step + 1)) {
                progress.deadline_misses.fetch_add(1, Ordering::Relaxed);
            }
            let send_to = {
                let mut live = live.lock().unwrap();
                for &(from, key) in &live.silenced {
                    if let Some(&k) = by_key.get(&key) {
                        pes[k].silenced_from = pes[k].silenced_from.min(from);
                    }
                }
                live.silenced.clear();
                live.current = Some(step);
                live.injections.retain(|&(tick, key, neuron)| {
                    if tick == step {
                        if let Some(&k) = by_key.get(&key) {
                            pes[k].injected.push(neuron);
                        }
                    }
                    tick > step
                });
                live.output
            };
            for (pe, out) in pes.iter_mut().zip(&mut fired) {
                out.clear();
                pe.tick(step, out);
            }
            for (pe, out) in pes.iter_mut().zip(&fired) {
                pe.record(step, out, self)?;
            }
            if output.is_none() {
                output = send_to.and_then(|addr| {
                    let ip: std::net::IpAddr = match addr.ip() {
                        ip if ip.is_loopback() => ip,
                        std::net::IpAddr::V4(_) => std::net::Ipv4Addr::UNSPECIFIED.into(),
                        std::net::IpAddr::V6(_) => std::net::Ipv6Addr::UNSPECIFIED.into(),
                    };
                    std::net::UdpSocket::bind((ip, 0)).ok()
                });
            }
            if let (Some(addr), Some(socket)) = (send_to, &output) {
                let recorded: Vec<(u32, Vec<u8>)> = pes
                    .iter()
                    .zip(&fired)
                    .filter(|(pe, _)| pe.image.recording.spikes)
                    .map(|(pe, out)| (pe.image.routing_key, out.clone()))
                    .collect();
                for payload in crate::protocol::live_spikes_payloads(&recorded) {
                    let datagram = crate::protocol::Datagram {
                        opcode: crate::protocol::Opcode::LiveSpikes,
                        seq: step,
                        response: false,
                        payload,
                    };
                    // Lost live output is the host's to notice (tick numbers); DRAM keeps the truth.
                    let _ = socket.send_to(&datagram.encode(), addr);
                }
            }
            for (source, out) in fired.iter().enumerate() {
                if out.is_empty() {
                    continue;
                }
                let (key, destinations) = (pes[source].image.routing_key, pes[source].image.destinations);
                for target in (0..PES_TOTAL).filter(|&t| destinations[t / 32] >> (t % 32) & 1 == 1) {
                    pes[index_of[target]].receive(key, out, step);
                }
            }
            progress.ticks.store(step + 1, Ordering::Relaxed);
            if let Some(wait) =
                tick_period.and_then(|p| (started + p * (step + 1)).checked_duration_since(Instant::now()))
            {
                std::thread::sleep(wait);
            }
        }
        Ok(())
    }
}

/// One PE while it runs: its decoded image and its state.
struct PeRuntime {
    image: PeImage,
    v: Vec<f32>,
    traces: [Vec<f32>; 3],
    refractory_left: Vec<u32>,
    /// `ring[channel][slot][neuron]`: exact integer input.
    ring: Vec<[Vec<i32>; DELAY_SLOTS]>,
    broadcast: [[i32; DELAY_SLOTS]; 3],
    /// Next stored spike of each stored program.
    cursors: Vec<usize>,
    seen: Vec<u32>,
    /// Live runs: a source PE's programs are silent from this tick on.
    silenced_from: u32,
    /// Live runs: neurons injected for the coming tick.
    injected: Vec<u8>,
    /// Spikes of the PE's neurons so far.
    fired: u64,
}

impl PeRuntime {
    fn new(image: PeImage) -> Self {
        let n = image.neurons as usize;
        let v = match &image.body {
            Body::Neurons { params, .. } => (0..n).map(|i| params.get(i).v_init).collect(),
            Body::Sources { .. } => vec![0.0; n],
        };
        let programs = match &image.body {
            Body::Sources { programs } => programs.len(),
            Body::Neurons { .. } => 0,
        };
        PeRuntime {
            image,
            v,
            traces: std::array::from_fn(|_| vec![0.0; n]),
            refractory_left: vec![0; n],
            ring: (0..3).map(|_| std::array::from_fn(|_| vec![0; n])).collect(),
            broadcast: [[0; DELAY_SLOTS]; 3],
            cursors: vec![0; programs],
            seen: vec![u32::MAX; n],
            silenced_from: u32::MAX,
            injected: Vec::new(),
            fired: 0,
        }
    }

    /// One tick: a neuron PE updates its neurons, a source PE runs its programs.
    fn tick(&mut self, step: u32, out: &mut Vec<u8>) {
        let n = self.image.neurons as usize;
        let slot = model::current_slot(step);
        match &self.image.body {
            Body::Neurons { model, params, .. } => {
                for i in 0..n {
                    let p: NeuronRecord = params.get(i);
                    for c in 0..3 {
                        let input = std::mem::take(&mut self.ring[c][slot][i]) + self.broadcast[c][slot];
                        self.traces[c][i] = model::decay_and_add(p.alpha[c], self.traces[c][i], input);
                    }
                    let drive = model::combine(*model, self.traces[0][i], self.traces[1][i], self.traces[2][i]);
                    let membrane = Membrane {
                        theta: p.theta,
                        beta: p.beta,
                        bias: p.bias,
                        v_reset: p.v_reset,
                        refractory: p.refractory,
                    };
                    if model::membrane_step(&membrane, &mut self.v[i], &mut self.refractory_left[i], drive) {
                        out.push(i as u8);
                    }
                }
                self.broadcast.iter_mut().for_each(|b| b[slot] = 0);
            }
            Body::Sources { programs } => {
                for neuron in std::mem::take(&mut self.injected) {
                    if (neuron as usize) < n {
                        fire(&mut self.seen, out, neuron, step);
                    }
                }
                let silent = step >= self.silenced_from;
                for (program, cursor) in programs.iter().zip(&mut self.cursors).filter(|_| !silent) {
                    match program {
                        Program::Stored(spikes) => {
                            while let Some(&packed) = spikes.get(*cursor) {
                                if packed >> 8 > step {
                                    break;
                                }
                                if packed >> 8 == step {
                                    fire(&mut self.seen, out, (packed & 0xFF) as u8, step);
                                }
                                *cursor += 1;
                            }
                        }
                        Program::Periodic(segments) => {
                            for (from, to, isi, phase) in segments {
                                if (*from..*to).contains(&step) {
                                    for i in 0..n {
                                        if model::periodic_fires(step, *from, *to, isi.get(i), phase.get(i)) {
                                            fire(&mut self.seen, out, i as u8, step);
                                        }
                                    }
                                }
                            }
                        }
                        Program::Poisson { seed, start, stop, first, thresholds } => {
                            if (*start..*stop).contains(&step) {
                                for i in 0..n {
                                    if model::poisson_fires(*seed, first + i as u32, step, thresholds.get(i)) {
                                        fire(&mut self.seen, out, i as u8, step);
                                    }
                                }
                            }
                        }
                    }
                }
                out.sort_unstable();
            }
        }
    }

    /// Apply the spikes of the PE whose keys start at `key` through the matching table entries.
    fn receive(&mut self, key: u32, neurons: &[u8], step: u32) {
        let Body::Neurons { table, .. } = &self.image.body else { return };
        let n = self.image.neurons as i64;
        for entry in table.iter().filter(|e| key & e.mask == e.key) {
            let c = entry.channel as usize;
            let weight = entry.weight as i32;
            let slot = model::arrival_slot(step, entry.delay as u32);
            for &j in neurons {
                match &entry.row {
                    Row::OneToOne { offset } => {
                        let t = j as i64 + *offset as i64;
                        if (0..n).contains(&t) {
                            self.ring[c][slot][t as usize] += weight;
                        }
                    }
                    Row::RingShift { src_start, post_start, pop_size, shift } => {
                        let global = (*src_start as u64 + j as u64 + *shift as u64) % *pop_size as u64;
                        let t = global as i64 - *post_start as i64;
                        if (0..n).contains(&t) {
                            self.ring[c][slot][t as usize] += weight;
                        }
                    }
                    Row::AllToAll { self_offset, allow_self } => {
                        self.broadcast[c][slot] += weight;
                        let t = j as i64 + *self_offset as i64;
                        if !allow_self && (0..n).contains(&t) {
                            self.ring[c][slot][t as usize] -= weight;
                        }
                    }
                    Row::List(rows) => {
                        for &(target, w, delay) in &rows[j as usize] {
                            self.ring[c][model::arrival_slot(step, delay as u32)][target as usize] += w as i32;
                        }
                    }
                }
            }
        }
    }

    /// Write this tick's spike bitfield (or, unrecorded, the spike count) and recorded voltages
    /// to DRAM.
    fn record(&mut self, step: u32, fired: &[u8], chip: &mut Chip) -> Result<(), ChipError> {
        self.fired += fired.len() as u64;
        let r: &Recording = &self.image.recording;
        let n = self.image.neurons as usize;
        if !r.spikes {
            chip.write_dram(r.count_address, &self.fired.to_le_bytes())?;
        }
        if r.spikes {
            let mut words = vec![0u32; n.div_ceil(32)];
            fired.iter().for_each(|&i| words[i as usize / 32] |= 1 << (i % 32));
            let bytes: Vec<u8> = words.iter().flat_map(|w| w.to_le_bytes()).collect();
            chip.write_dram(r.spike_address + step as u64 * Recording::spike_bytes_per_tick(n), &bytes)?;
        }
        if !r.voltages.is_empty() {
            let bytes: Vec<u8> = r.voltages.iter().flat_map(|&i| self.v[i as usize].to_le_bytes()).collect();
            chip.write_dram(r.voltage_address + step as u64 * bytes.len() as u64, &bytes)?;
        }
        Ok(())
    }
}

fn fire(seen: &mut [u32], out: &mut Vec<u8>, neuron: u8, step: u32) {
    if seen[neuron as usize] != step {
        seen[neuron as usize] = step;
        out.push(neuron);
    }
}
