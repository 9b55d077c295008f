//! The emulated board: its chips' PE SRAMs (148 user PEs per chip), their multicast routers and
//! chip-to-chip links, a sparse DRAM, and a tick loop in which every active PE runs the PE
//! program (`firmware/s2pe.c`, compiled natively) on its own memory image, while the routers
//! carry its multicast packets by their tables (`board::walk`), the links' traffic is counted
//! against their modelled timing, and the board takes DRAM writes and delivers the host's live
//! messages. Nothing here sees a job spec, and nothing here computes a neuron: the program does.

use crate::board::{walk, BoardKind, Layout, Link, RouterEntry, HOP_NS, LINK_NS_PER_PACKET, ROUTER_ENTRIES};
use crate::budget::{PeClock, TickLoad, DEFAULT_TICK};
use crate::chip::{DRAM_BYTES, SRAM_BYTES_PER_PE};
use crate::firmware::{BootError, BootedPe, Event, PeTrace, TickOutput};
use crate::image::{self, ImageError, PeImage};
use std::collections::BTreeMap;
use std::collections::HashMap;
use std::sync::atomic::{AtomicBool, AtomicU32, AtomicU64, Ordering};
use std::sync::Mutex;
use std::time::{Duration, Instant};

const DRAM_PAGE: u64 = 1 << 16;

/// Why the emulated chip refused a memory access or could not run its images.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ChipError {
    /// A request named a PE outside the board's user PEs.
    #[error("PE {pe} is not a user PE of this board (0..{pes})")]
    NoSuchPe {
        /// The PE index the request named.
        pe: u16,
        /// The board's user PEs.
        pes: usize,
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
    /// The routers deliver a PE's spikes to a PE that is not active.
    #[error("the routers send PE {pe}'s spikes (key {key:#x}) to PE {target}, which is not active")]
    BadRoute {
        /// The sending PE.
        pe: u16,
        /// The packet's key.
        key: u32,
        /// The inactive PE it reached.
        target: u16,
    },
    /// A packet was lost: routed off the board's edge, or looping.
    #[error("the routers lost PE {pe}'s spikes (key {key:#x}): chip {chip} sends them {link}, off the board or round a loop")]
    PacketDropped {
        /// The sending PE.
        pe: u16,
        /// The packet's key.
        key: u32,
        /// The chip where it was lost (board order).
        chip: usize,
        /// The link it was sent on.
        link: Link,
    },
    /// A router table write named a chip the board lacks, or more entries than a router holds.
    #[error("{0}")]
    Routes(String),
    /// The PE program refused an active PE's image.
    #[error("PE {pe}: the PE program refused its image: {error}")]
    Boot {
        /// The active PE whose image the program refused.
        pe: u16,
        /// What the program's boot check found.
        error: BootError,
    },
}

/// The board's chips: memory, routers and links.
pub struct Chips {
    /// The chips and their links.
    layout: Layout,
    /// Each user PE's data memory (dense board index), word-aligned as the PE program reads it;
    /// allocated on first write (a 48-chip board's SRAM is 795 MB), zero until then.
    sram: Vec<Option<Box<[u32]>>>,
    /// Each chip's multicast router table.
    routers: Vec<Vec<RouterEntry>>,
    dram: Dram,
    /// Which PEs run at the next `Chips::run`, by dense index; set by the `SetActive` request.
    pub active: Vec<bool>,
    /// When `Some`, each run replaces it with the trace of every active PE (tests replay these
    /// on the cross-compiled program).
    pub traces: Option<Vec<PeTrace>>,
}

impl Chips {
    /// A board of `kind`, its memory clear and its routers empty.
    pub fn new(kind: BoardKind) -> Chips {
        let layout = kind.layout();
        Chips {
            sram: (0..kind.user_pes()).map(|_| None).collect(),
            routers: vec![Vec::new(); layout.chips.len()],
            dram: Dram::default(),
            active: vec![false; kind.user_pes()],
            traces: None,
            layout,
        }
    }
}

/// The board's DRAM: 64 KiB pages, allocated on first write.
#[derive(Default)]
struct Dram(BTreeMap<u64, Box<[u8]>>);

impl Dram {
    fn range(address: u64, len: usize) -> Result<(), ChipError> {
        match address.checked_add(len as u64) {
            Some(end) if end <= DRAM_BYTES => Ok(()),
            _ => Err(ChipError::DramOverflow { address, len }),
        }
    }

    fn write(&mut self, address: u64, data: &[u8]) -> Result<(), ChipError> {
        Self::range(address, data.len())?;
        let mut at = 0;
        while at < data.len() {
            let a = address + at as u64;
            let (page, offset) = (a / DRAM_PAGE, (a % DRAM_PAGE) as usize);
            let n = (DRAM_PAGE as usize - offset).min(data.len() - at);
            let block = self.0.entry(page).or_insert_with(|| vec![0; DRAM_PAGE as usize].into_boxed_slice());
            block[offset..offset + n].copy_from_slice(&data[at..at + n]);
            at += n;
        }
        Ok(())
    }

    fn read(&self, address: u64, len: usize) -> Result<Vec<u8>, ChipError> {
        Self::range(address, len)?;
        let mut out = vec![0; len];
        let mut at = 0;
        while at < len {
            let a = address + at as u64;
            let (page, offset) = (a / DRAM_PAGE, (a % DRAM_PAGE) as usize);
            let n = (DRAM_PAGE as usize - offset).min(len - at);
            if let Some(block) = self.0.get(&page) {
                out[at..at + n].copy_from_slice(&block[offset..offset + n]);
            }
            at += n;
        }
        Ok(out)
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
    /// Packets the chip-to-chip links carried (each link crossed counts once).
    pub link_packets: AtomicU64,
    /// The most packets one link carried in one tick.
    pub busiest_link: AtomicU32,
    /// The modelled time the links needed in the busiest tick, in nanoseconds: the deepest
    /// packet's hops times `HOP_NS`, plus the busiest link's packets times `LINK_NS_PER_PACKET`.
    pub worst_tick_ns: AtomicU64,
    /// Paced ticks whose modelled link time exceeded the tick period: on hardware their last
    /// packets would arrive after the next tick began.
    pub late_ticks: AtomicU32,
    /// The slowest PE's predicted instructions in each tick (`budget`), against the tick.
    pub tick_load: Mutex<TickLoad>,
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

/// SRAM of a PE never written: zero.
static ZERO_SRAM: [u32; SRAM_BYTES_PER_PE / 4] = [0; SRAM_BYTES_PER_PE / 4];

impl Chips {
    fn pe(&self, pe: u16) -> Result<usize, ChipError> {
        ((pe as usize) < self.sram.len()).then_some(pe as usize).ok_or(ChipError::NoSuchPe { pe, pes: self.sram.len() })
    }

    /// Write `data` at byte `offset` of PE `pe`'s SRAM; refused for a non-user PE or past the SRAM's end.
    pub fn write_sram(&mut self, pe: u16, offset: u32, data: &[u8]) -> Result<(), ChipError> {
        let index = self.check_sram(pe, offset, data.len())?;
        let memory = self.sram[index].get_or_insert_with(|| vec![0; SRAM_BYTES_PER_PE / 4].into_boxed_slice());
        bytemuck::cast_slice_mut::<u32, u8>(memory)[offset as usize..][..data.len()].copy_from_slice(data);
        Ok(())
    }

    /// Write entries `first..` of chip `chip`'s router table, which is `length` entries long
    /// from now on (entries past it are gone); refused for a chip the board lacks, a table longer
    /// than a router holds, or entries past `length`.
    pub fn write_routes(
        &mut self,
        chip: usize,
        length: usize,
        first: usize,
        entries: &[RouterEntry],
    ) -> Result<(), ChipError> {
        let chips = self.routers.len();
        let table = self
            .routers
            .get_mut(chip)
            .ok_or_else(|| ChipError::Routes(format!("chip {chip} is not on this board ({chips} chips)")))?;
        if length > ROUTER_ENTRIES {
            return Err(ChipError::Routes(format!(
                "chip {chip}'s router holds {ROUTER_ENTRIES} entries, not {length}"
            )));
        }
        if first + entries.len() > length {
            return Err(ChipError::Routes(format!(
                "entries {first}..{} run past chip {chip}'s table of {length}",
                first + entries.len()
            )));
        }
        // An entry not yet written matches only the key 0xFFFFFFFF, which no PE sends.
        table.resize(length, RouterEntry { key: !0, mask: !0, route: Default::default() });
        table[first..first + entries.len()].copy_from_slice(entries);
        Ok(())
    }

    /// Read `len` bytes at byte `offset` of PE `pe`'s SRAM; refused for a non-user PE or past the SRAM's end.
    pub fn read_sram(&self, pe: u16, offset: u32, len: usize) -> Result<Vec<u8>, ChipError> {
        self.sram(pe, offset, len).map(<[u8]>::to_vec)
    }

    /// The `len` bytes at byte `offset` of PE `pe`'s SRAM, in place.
    pub fn sram(&self, pe: u16, offset: u32, len: usize) -> Result<&[u8], ChipError> {
        let index = self.check_sram(pe, offset, len)?;
        let memory = self.sram[index].as_deref().unwrap_or(&ZERO_SRAM);
        Ok(&bytemuck::cast_slice::<u32, u8>(memory)[offset as usize..][..len])
    }

    /// The index of PE `pe`'s SRAM if `len` bytes at `offset` lie inside it.
    pub fn check_sram(&self, pe: u16, offset: u32, len: usize) -> Result<usize, ChipError> {
        let index = self.pe(pe)?;
        match (offset as usize).checked_add(len) {
            Some(end) if end <= SRAM_BYTES_PER_PE => Ok(index),
            _ => Err(ChipError::SramOverflow { pe, offset, len }),
        }
    }

    /// Write `data` at byte `address` of the board's DRAM; 64 KiB pages are allocated on first write.
    pub fn write_dram(&mut self, address: u64, data: &[u8]) -> Result<(), ChipError> {
        self.dram.write(address, data)
    }

    /// Read `len` bytes at byte `address` of the board's DRAM; bytes never written read as zero.
    pub fn read_dram(&self, address: u64, len: usize) -> Result<Vec<u8>, ChipError> {
        self.dram.read(address, len)
    }

    /// Start every active PE from its SRAM image and run the ticks its timer region asks for.
    /// `tick_period` paces ticks to wall-clock time (None: free-running). Each PE runs the PE
    /// program (`firmware`) on its own SRAM; the chip around it routes packets, takes DRAM
    /// writes and host messages, and keeps the PEs in lockstep.
    pub fn run(
        &mut self,
        tick_period: Option<Duration>,
        progress: &Progress,
        live: &Mutex<Live>,
    ) -> Result<(), ChipError> {
        let Chips { layout, sram, routers, dram, active, traces } = self;
        for (memory, _) in sram.iter_mut().zip(active.iter()).filter(|(_, &a)| a) {
            memory.get_or_insert_with(|| vec![0; SRAM_BYTES_PER_PE / 4].into_boxed_slice());
        }
        // Each active PE's image, and the PE (its SRAM) it was read from: the image's own PE
        // field is the loader's word, not the chip's.
        let mut images: Vec<PeImage> = Vec::new();
        let mut slots: Vec<usize> = Vec::new();
        let mut index_of = vec![usize::MAX; sram.len()];
        for pe in (0..sram.len()).filter(|&p| active[p]) {
            let memory = sram[pe].as_deref().expect("allocated above");
            let image = image::decode(bytemuck::cast_slice(memory))
                .map_err(|error| ChipError::Image { pe: pe as u16, error })?;
            index_of[pe] = images.len();
            images.push(image);
            slots.push(pe);
        }
        // The chip runs as long as its longest job; a PE whose own run (its timer region) has
        // ended idles: several jobs of different lengths share a chip run.
        let steps = images.iter().map(|p| p.steps).max();
        // Where a packet goes depends on its sender's chip and the key bits some entry looks
        // at: each such pair is walked through the routers once per run.
        let looked_at = routers.iter().flatten().fold(0u32, |bits, entry| bits | entry.mask);
        let mut deliveries: HashMap<(usize, u32), Delivery> = HashMap::new();
        let mut link_load = vec![0u32; layout.chips.len() * Link::ALL.len()];
        let by_key: std::collections::HashMap<u32, usize> =
            images.iter().enumerate().map(|(k, p)| (p.routing_key, k)).collect();
        let mut trace: Option<Vec<PeTrace>> = traces.is_some().then(|| {
            slots
                .iter()
                .map(|&pe| PeTrace {
                    pe: pe as u16,
                    sram: sram[pe].as_deref().expect("allocated above").to_vec(),
                    events: Vec::new(),
                    ticks: Vec::new(),
                })
                .collect()
        });
        let mut pes: Vec<BootedPe> = Vec::new();
        for (pe, memory) in sram.iter_mut().enumerate().filter(|(p, _)| active[*p]) {
            let memory = memory.as_deref_mut().expect("allocated above");
            pes.push(BootedPe::boot(memory).map_err(|error| ChipError::Boot { pe: pe as u16, error })?);
        }
        // Live output leaves from a socket of its own, never the protocol's, made only when a
        // host has registered for it (on loopback when the host is local).
        let mut output: Option<std::net::UdpSocket> = None;
        let started = Instant::now();
        let mut outs: Vec<TickOutput> = vec![TickOutput::default(); pes.len()];
        // Each PE's predicted instructions per tick (`budget`): its own work, then the spikes
        // it receives; the slowest sets the chip's tick.
        let own_work: Vec<crate::budget::OwnTick> = images.iter().map(crate::budget::OwnTick::of).collect();
        let mut work: Vec<u64> = vec![0; pes.len()];
        let mut last_sources = crate::budget::LastSources::new(pes.len());
        let tick_holds = PeClock::default().instructions_in(tick_period.unwrap_or(DEFAULT_TICK).as_secs_f64()) as u64;
        for step in 0..steps.unwrap_or(0) {
            if progress.stop.load(Ordering::Relaxed) {
                break;
            }
            // Wait for the host's grant.
            while live.lock().unwrap().granted.is_some_and(|g| step > g) {
                if progress.stop.load(Ordering::Relaxed) {
                    break;
                }
                std::thread::sleep(Duration::from_micros(50));
            }
            if progress.stop.load(Ordering::Relaxed) {
                break;
            }
            // A tick that starts only after its slot has passed — held at the grant or behind
            // the clock — misses its deadline (the CPU twin counts late ticks alike).
            if tick_period.is_some_and(|period| started.elapsed() > period * (step + 1)) {
                progress.deadline_misses.fetch_add(1, Ordering::Relaxed);
            }
            let send_to = {
                let mut live = live.lock().unwrap();
                for (from, key) in live.silenced.drain(..) {
                    if let Some(&k) = by_key.get(&key) {
                        pes[k].silence(from);
                        note(&mut trace, k, Event::Silence(from));
                    }
                }
                live.current = Some(step);
                live.injections.retain(|&(tick, key, neuron)| {
                    if tick == step {
                        if let Some(&k) = by_key.get(&key) {
                            pes[k].inject(neuron as u32);
                            note(&mut trace, k, Event::Inject(neuron as u32));
                        }
                    }
                    tick > step
                });
                live.output
            };
            for (k, (pe, out)) in pes.iter_mut().zip(&mut outs).enumerate() {
                if step >= images[k].steps {
                    out.clear();
                    work[k] = 0;
                    continue;
                }
                pe.tick(out);
                work[k] = own_work[k].with(out.spikes.len());
                note(&mut trace, k, Event::Tick);
                for write in &out.dram {
                    dram.write(write.address, out.data(write))?;
                }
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
                let recorded: Vec<(u32, Vec<u8>)> = images
                    .iter()
                    .zip(&outs)
                    .filter(|(_, out)| out.live.is_some())
                    .map(|(image, out)| (image.routing_key, out.live_neurons()))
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
            // The routers: every packet of the tick reaches the PEs its key's entries send it
            // to before the next tick; the links' load gives the tick's modelled network time.
            link_load.fill(0);
            let mut deepest = 0;
            for (source, out) in outs.iter().enumerate() {
                let pe = slots[source] as u16;
                for &key in &out.spikes {
                    let at = (Layout::place(pe).0, key & looked_at);
                    let delivery = match deliveries.entry(at) {
                        std::collections::hash_map::Entry::Occupied(known) => known.into_mut(),
                        std::collections::hash_map::Entry::Vacant(new) => {
                            new.insert(Delivery::walked(layout, routers, &index_of, &images, pe, key)?)
                        }
                    };
                    for (&target, &cost) in delivery.targets.iter().zip(&delivery.costs) {
                        pes[target].packet(key);
                        work[target] += cost + if cost > 0 { last_sources.search(target, key) } else { 0 };
                        note(&mut trace, target, Event::Packet(key));
                    }
                    for &link in &delivery.links {
                        link_load[link] += 1;
                    }
                    deepest = deepest.max(delivery.hops);
                }
            }
            let busiest = link_load.iter().copied().max().unwrap_or(0);
            let network_ns = deepest as u64 * HOP_NS + busiest as u64 * LINK_NS_PER_PACKET;
            progress.link_packets.fetch_add(link_load.iter().map(|&n| n as u64).sum(), Ordering::Relaxed);
            progress.busiest_link.fetch_max(busiest, Ordering::Relaxed);
            progress.worst_tick_ns.fetch_max(network_ns, Ordering::Relaxed);
            if tick_period.is_some_and(|period| network_ns as u128 > period.as_nanos()) {
                progress.late_ticks.fetch_add(1, Ordering::Relaxed);
            }
            let slowest = work.iter().copied().max().unwrap_or(0);
            progress.tick_load.lock().unwrap().count(step, slowest, work.iter().sum(), tick_holds);
            if let Some(trace) = trace.as_mut() {
                trace.iter_mut().zip(&outs).for_each(|(t, out)| t.ticks.push(out.clone()));
            }
            progress.ticks.store(step + 1, Ordering::Relaxed);
            if let Some(wait) =
                tick_period.and_then(|p| (started + p * (step + 1)).checked_duration_since(Instant::now()))
            {
                std::thread::sleep(wait);
            }
        }
        if let Some(trace) = trace {
            *traces = Some(trace);
        }
        Ok(())
    }
}

/// Where the routers take one sender's packets of one key: the active PEs they reach (indices
/// into the run's PEs), what the packet costs each of them (`budget::packet`), the links they
/// cross (`chip * 6 + link`) and their deepest hop.
struct Delivery {
    targets: Vec<usize>,
    costs: Vec<u64>,
    links: Vec<usize>,
    hops: u32,
}

impl Delivery {
    fn walked(
        layout: &Layout,
        routers: &[Vec<RouterEntry>],
        index_of: &[usize],
        images: &[PeImage],
        pe: u16,
        key: u32,
    ) -> Result<Delivery, ChipError> {
        let walked = walk(layout, routers, pe, key);
        if let Some(&(chip, link)) = walked.dropped.first() {
            return Err(ChipError::PacketDropped { pe, key, chip, link });
        }
        let targets = walked
            .delivered
            .iter()
            .map(|&target| match index_of[target as usize] {
                usize::MAX => Err(ChipError::BadRoute { pe, key, target }),
                index => Ok(index),
            })
            .collect::<Result<Vec<usize>, _>>()?;
        let costs = targets.iter().map(|&target| crate::budget::packet(&images[target], key)).collect();
        let links = walked.links.iter().map(|&(chip, link)| chip * Link::ALL.len() + link as usize).collect();
        Ok(Delivery { targets, costs, links, hops: walked.hops })
    }
}

/// Record an event of PE `k` when the run is traced.
fn note(trace: &mut Option<Vec<PeTrace>>, k: usize, event: Event) {
    if let Some(trace) = trace.as_mut() {
        trace[k].events.push(event);
    }
}
