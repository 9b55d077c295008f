//! The emulated board on the network: serves the transceiver protocol on UDP, runs the chip in
//! a thread of its own, and can misbehave on purpose (drop, duplicate, delay, reorder and corrupt
//! datagrams; stop answering; reboot and lose its memory) so that tests can prove the host copes.

use crate::board::{BoardKind, RouterEntry};
use crate::chip::{DRAM_BYTES, PES_TOTAL, PES_USER, SRAM_BYTES_PER_PE};
use crate::emulator::{Chips, Live, Progress};
use crate::firmware::PeTrace;
use crate::protocol::{
    crc32, random_u64, ChipInfo, Code, Datagram, Fields, MemoryVersion, NetworkStats, Opcode, Receiver, RunState,
    Status,
};
use s2_proto::model::mix64;
use std::collections::{HashMap, VecDeque};
use std::net::{SocketAddr, UdpSocket};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

/// Probabilities (0..=1) of each fault, applied to requests and to responses alike.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Faults {
    /// Probability that a datagram is lost.
    pub drop: f64,
    /// Probability that a datagram is delivered twice.
    pub duplicate: f64,
    /// Probability that a datagram is held back for `delay_for`.
    pub delay: f64,
    /// How long a delayed datagram is held back.
    pub delay_for: Duration,
    /// Probability that a datagram is held back about 3 ms, so that the next one overtakes it.
    pub reorder: f64,
    /// Probability that one byte of a datagram is altered (bit 5 flipped), which its CRC-32 then rejects.
    pub corrupt: f64,
    /// Seed of the fault draws, so that a sequence of faults can be repeated.
    pub seed: u64,
}

struct Control {
    faults: Mutex<Faults>,
    mute: AtomicBool,
    reboot: AtomicBool,
    /// Requests to execute before a reboot (0: none planned).
    reboot_after: std::sync::atomic::AtomicU32,
    shutdown: AtomicBool,
    /// `Some` while runs are traced: the traces of the last run.
    traces: Mutex<Option<Vec<PeTrace>>>,
}

/// A running emulated board. Dropping the handle shuts it down.
pub struct EmulatorHandle {
    addr: SocketAddr,
    control: Arc<Control>,
    thread: Option<JoinHandle<()>>,
}

impl EmulatorHandle {
    /// The UDP address the board listens on.
    pub fn addr(&self) -> SocketAddr {
        self.addr
    }
    /// Replace the fault probabilities from now on.
    pub fn set_faults(&self, faults: Faults) {
        *self.control.faults.lock().unwrap() = faults;
    }
    /// Stop answering (true) or answer again (false).
    pub fn mute(&self, mute: bool) {
        self.control.mute.store(mute, Ordering::SeqCst);
    }
    /// Lose all memory and state, as after a power cycle.
    pub fn reboot(&self) {
        self.control.reboot.store(true, Ordering::SeqCst);
    }
    /// Lose all memory and state just before executing the `requests`-th request from now
    /// (1: the next), as a power cycle in the middle of a host's work would.
    pub fn reboot_after(&self, requests: u32) {
        self.control.reboot_after.store(requests, Ordering::SeqCst);
    }
    /// Trace every PE of the runs from now on (what each received and did), for [`Self::take_traces`].
    pub fn record_traces(&self) {
        *self.control.traces.lock().unwrap() = Some(Vec::new());
    }
    /// The traces of the last run since [`Self::record_traces`] (empty if none ran); a run's
    /// traces are in place before the board reports the run done.
    pub fn take_traces(&self) -> Vec<PeTrace> {
        self.control.traces.lock().unwrap().as_mut().map(std::mem::take).unwrap_or_default()
    }
}

impl Drop for EmulatorHandle {
    fn drop(&mut self) {
        self.control.shutdown.store(true, Ordering::SeqCst);
        if let Some(thread) = self.thread.take() {
            let _ = thread.join();
        }
    }
}

/// Start an emulated one-chip board listening on `bind` (use port 0 for a free port).
pub fn spawn(bind: SocketAddr, faults: Faults) -> std::io::Result<EmulatorHandle> {
    spawn_board(bind, faults, BoardKind::OneChip)
}

/// Start an emulated board of `kind` listening on `bind` (use port 0 for a free port).
pub fn spawn_board(bind: SocketAddr, faults: Faults, kind: BoardKind) -> std::io::Result<EmulatorHandle> {
    let socket = UdpSocket::bind(bind)?;
    socket.set_read_timeout(Some(Duration::from_millis(2)))?;
    let addr = socket.local_addr()?;
    let control = Arc::new(Control {
        faults: Mutex::new(faults),
        mute: AtomicBool::new(false),
        reboot: AtomicBool::new(false),
        reboot_after: std::sync::atomic::AtomicU32::new(0),
        shutdown: AtomicBool::new(false),
        traces: Mutex::new(None),
    });
    let server_control = control.clone();
    let thread = std::thread::Builder::new()
        .name("s2-board-emu".into())
        .spawn(move || Server::new(socket, server_control, kind).serve())?;
    Ok(EmulatorHandle { addr, control, thread: Some(thread) })
}

/// The chips, their run thread and what the host can see of them.
struct Board {
    chip: Arc<Mutex<Chips>>,
    progress: Arc<Progress>,
    live: Arc<Mutex<Live>>,
    status: Arc<Mutex<Status>>,
    run: Option<JoinHandle<()>>,
}

impl Board {
    fn new(kind: BoardKind) -> Board {
        Board::with(Arc::new(Mutex::new(Chips::new(kind))))
    }

    /// A board in its idle run state around `chip`'s memory.
    fn with(chip: Arc<Mutex<Chips>>) -> Board {
        Board {
            chip,
            progress: Arc::new(Progress::default()),
            live: Arc::new(Mutex::new(Live::default())),
            status: Arc::new(Mutex::new(Status::new(RunState::Idle))),
            run: None,
        }
    }

    fn running(&self) -> bool {
        self.status.lock().unwrap().state == RunState::Running
    }

    fn halt(&mut self) {
        self.progress.stop.store(true, Ordering::SeqCst);
        if let Some(run) = self.run.take() {
            let _ = run.join();
        }
    }
}

/// The links' counters of a run so far.
fn network_of(progress: &Progress) -> NetworkStats {
    NetworkStats {
        link_packets: progress.link_packets.load(Ordering::SeqCst),
        busiest_link: progress.busiest_link.load(Ordering::SeqCst),
        worst_tick_ns: progress.worst_tick_ns.load(Ordering::SeqCst),
        late_ticks: progress.late_ticks.load(Ordering::SeqCst),
    }
}

struct Server {
    socket: UdpSocket,
    control: Arc<Control>,
    board: Board,
    /// Responses already sent, by (client, seq): a repeated request gets the same answer and
    /// is not executed twice.
    answered: HashMap<(SocketAddr, u32), Vec<u8>>,
    answered_order: VecDeque<(SocketAddr, u32)>,
    /// Datagrams held back by delay or reorder faults: (due, inbound?, bytes, peer).
    held: Vec<(Instant, bool, Vec<u8>, SocketAddr)>,
    rng: u64,
    /// The memory epoch (changes whenever memory is lost: start-up, reboot, reset) and the SRAM
    /// writes since; `Prepare` and `SetActive` report it and `Start` must name it.
    memory: MemoryVersion,
    /// The board's chips and links.
    kind: BoardKind,
}

const ANSWER_CACHE: usize = 8192;

/// A random memory epoch other than `previous`.
fn new_epoch(previous: u64) -> u64 {
    std::iter::repeat_with(random_u64).find(|&epoch| epoch != previous).expect("an endless supply")
}

impl Server {
    fn new(socket: UdpSocket, control: Arc<Control>, kind: BoardKind) -> Server {
        let seed = control.faults.lock().unwrap().seed;
        Server {
            socket,
            control,
            board: Board::new(kind),
            kind,
            answered: HashMap::new(),
            answered_order: VecDeque::new(),
            held: Vec::new(),
            rng: seed,
            memory: MemoryVersion { epoch: new_epoch(0), sram_writes: 0 },
        }
    }

    fn memory_lost(&mut self) {
        self.board.halt();
        self.board = Board::new(self.kind);
        self.memory = MemoryVersion { epoch: new_epoch(self.memory.epoch), sram_writes: 0 };
    }

    fn chance(&mut self, p: f64) -> bool {
        self.rng = self.rng.wrapping_add(1);
        p > 0.0 && ((mix64(self.rng) >> 11) as f64 / (1u64 << 53) as f64) < p
    }

    fn serve(mut self) {
        let mut buffer = vec![0u8; 65536];
        let mut receiver = Receiver::new();
        while !self.control.shutdown.load(Ordering::SeqCst) {
            if self.control.reboot.swap(false, Ordering::SeqCst) {
                self.memory_lost();
                self.answered.clear();
                self.answered_order.clear();
                self.held.clear();
            }
            self.release_held();
            // No datagram (timeout, a poll that found none, a transient error): look again.
            if let Ok((n, peer)) = receiver.recv_from(&self.socket, &mut buffer) {
                if !self.control.mute.load(Ordering::SeqCst) {
                    self.inbound(buffer[..n].to_vec(), peer);
                }
            }
        }
        self.board.halt();
    }

    fn release_held(&mut self) {
        let now = Instant::now();
        let (due, later): (Vec<_>, Vec<_>) = std::mem::take(&mut self.held).into_iter().partition(|h| h.0 <= now);
        self.held = later;
        for (_, inbound, bytes, peer) in due {
            if inbound {
                self.handle(&bytes, peer);
            } else {
                let _ = self.socket.send_to(&bytes, peer);
            }
        }
    }

    /// Apply faults to a datagram travelling `inbound` (request) or out (response).
    fn faulty(&mut self, mut bytes: Vec<u8>, peer: SocketAddr, inbound: bool) -> Vec<Vec<u8>> {
        let faults = *self.control.faults.lock().unwrap();
        if self.chance(faults.drop) {
            return Vec::new();
        }
        if self.chance(faults.corrupt) && !bytes.is_empty() {
            let at = (mix64(self.rng) as usize) % bytes.len();
            bytes[at] ^= 0x20;
        }
        let delay = if self.chance(faults.delay) { Some(faults.delay_for) } else { None };
        let reorder = self.chance(faults.reorder);
        if delay.is_some() || reorder {
            // A reordered datagram is held a little, so that the next one overtakes it.
            let wait = delay.unwrap_or(Duration::from_millis(3));
            self.held.push((Instant::now() + wait, inbound, bytes, peer));
            return Vec::new();
        }
        if self.chance(faults.duplicate) {
            return vec![bytes.clone(), bytes];
        }
        vec![bytes]
    }

    fn inbound(&mut self, bytes: Vec<u8>, peer: SocketAddr) {
        for copy in self.faulty(bytes, peer, true) {
            self.handle(&copy, peer);
        }
    }

    fn handle(&mut self, bytes: &[u8], peer: SocketAddr) {
        // Corrupted or foreign datagrams are ignored; the host retries.
        let Ok(request) = Datagram::decode(bytes) else { return };
        if request.response {
            return;
        }
        let key = (peer, request.seq);
        let response = if let Some(cached) = self.answered.get(&key) {
            cached.clone()
        } else {
            let due = self.control.reboot_after.fetch_update(Ordering::SeqCst, Ordering::SeqCst, |n| n.checked_sub(1));
            if due == Ok(1) {
                self.memory_lost();
            }
            let (code, payload) = self.execute(&request, peer);
            let mut body = vec![code as u8];
            body.extend_from_slice(&payload);
            let response =
                Datagram { opcode: request.opcode, seq: request.seq, response: true, payload: body }.encode();
            self.answered.insert(key, response.clone());
            self.answered_order.push_back(key);
            if self.answered_order.len() > ANSWER_CACHE {
                let old = self.answered_order.pop_front().unwrap();
                self.answered.remove(&old);
            }
            response
        };
        for copy in self.faulty(response, peer, false) {
            let _ = self.socket.send_to(&copy, peer);
        }
    }

    fn execute(&mut self, request: &Datagram, peer: SocketAddr) -> (Code, Vec<u8>) {
        let mut f = Fields(&request.payload);
        let malformed = || (Code::Malformed, b"payload too short".to_vec());
        let refused = |e: &dyn std::fmt::Display| (Code::Refused, e.to_string().into_bytes());
        let memory_op = matches!(
            request.opcode,
            Opcode::WriteSram
                | Opcode::ReadSram
                | Opcode::WriteDram
                | Opcode::ReadDram
                | Opcode::SetActive
                | Opcode::WriteRoutes
        );
        if memory_op && self.board.running() {
            return (Code::Busy, b"the chip is running".to_vec());
        }
        match request.opcode {
            Opcode::ChipInfo => {
                let info = ChipInfo {
                    pes_total: PES_TOTAL as u16,
                    pes_user: PES_USER as u16,
                    sram_bytes_per_pe: SRAM_BYTES_PER_PE as u32,
                    dram_bytes: DRAM_BYTES,
                    board: self.kind,
                };
                (Code::Ok, info.encode())
            }
            Opcode::WriteRoutes => {
                let (Some(chip), Some(length), Some(first)) = (f.u16(), f.u16(), f.u16()) else { return malformed() };
                let rest = f.rest();
                if rest.len() % RouterEntry::BYTES != 0 {
                    return malformed();
                }
                let entries: Vec<RouterEntry> =
                    rest.chunks(RouterEntry::BYTES).map(|e| RouterEntry::decode(e).expect("whole entries")).collect();
                let mut chips = self.board.chip.lock().unwrap();
                match chips.write_routes(chip as usize, length as usize, first as usize, &entries) {
                    Ok(()) => {
                        self.memory.sram_writes += 1;
                        (Code::Ok, Vec::new())
                    }
                    Err(e) => refused(&e),
                }
            }
            Opcode::WriteSram => {
                // Every piece is checked before any is written: a refused request changes nothing.
                let mut pieces = Vec::new();
                while !f.0.is_empty() {
                    let (Some(pe), Some(offset), Some(len)) = (f.u16(), f.u32(), f.u16()) else { return malformed() };
                    let Some(data) = f.bytes(len as usize) else { return malformed() };
                    pieces.push((pe, offset, data));
                }
                let mut chip = self.board.chip.lock().unwrap();
                if let Some(e) =
                    pieces.iter().find_map(|&(pe, offset, data)| chip.check_sram(pe, offset, data.len()).err())
                {
                    return refused(&e);
                }
                let mut crcs = Vec::with_capacity(4 * pieces.len());
                self.memory.sram_writes += 1;
                for (pe, offset, data) in pieces {
                    chip.write_sram(pe, offset, data).expect("checked above");
                    let held = chip.sram(pe, offset, data.len()).expect("checked above");
                    crcs.extend_from_slice(&crc32(held).to_le_bytes());
                }
                (Code::Ok, crcs)
            }
            Opcode::ReadSram => {
                let (Some(pe), Some(offset), Some(len)) = (f.u16(), f.u32(), f.u16()) else { return malformed() };
                match self.board.chip.lock().unwrap().read_sram(pe, offset, len as usize) {
                    Ok(data) => (Code::Ok, data),
                    Err(e) => refused(&e),
                }
            }
            Opcode::WriteDram => {
                let Some(address) = f.u64() else { return malformed() };
                match self.board.chip.lock().unwrap().write_dram(address, f.rest()) {
                    Ok(()) => (Code::Ok, Vec::new()),
                    Err(e) => refused(&e),
                }
            }
            Opcode::ReadDram => {
                let (Some(address), Some(len)) = (f.u64(), f.u16()) else { return malformed() };
                match self.board.chip.lock().unwrap().read_dram(address, len as usize) {
                    Ok(data) => (Code::Ok, data),
                    Err(e) => refused(&e),
                }
            }
            Opcode::SetActive => {
                if f.0.len() % 4 != 0 {
                    return malformed();
                }
                let words: Vec<u32> = std::iter::from_fn(|| f.u32()).collect();
                let mut chip = self.board.chip.lock().unwrap();
                let pes = chip.active.len();
                let set = |pe: usize| words.get(pe / 32).is_some_and(|w| w >> (pe % 32) & 1 == 1);
                if let Some(pe) = (pes..32 * words.len()).find(|&pe| set(pe)) {
                    chip.active.fill(false);
                    return refused(&format!("PE {pe} is not a user PE of this board (0..{pes})"));
                }
                for pe in 0..pes {
                    chip.active[pe] = set(pe);
                }
                (Code::Ok, self.memory.encode().to_vec())
            }
            Opcode::Start => {
                let (Some(period_us), Some(loaded)) = (f.u32(), MemoryVersion::decode(&mut f)) else {
                    return malformed();
                };
                if self.board.running() {
                    return (Code::Busy, b"already running".to_vec());
                }
                if loaded.epoch != self.memory.epoch {
                    return refused(&format!(
                        "memory was lost since loading (epoch {:#018x}, loaded at {:#018x})",
                        self.memory.epoch, loaded.epoch
                    ));
                }
                if loaded.sram_writes != self.memory.sram_writes {
                    return refused(&format!(
                        "SRAM was written since loading ({} write requests, {} at loading)",
                        self.memory.sram_writes, loaded.sram_writes
                    ));
                }
                self.board.halt();
                self.board.progress = Arc::new(Progress::default());
                *self.board.status.lock().unwrap() = Status::new(RunState::Running);
                // A grant made before the start holds from the first tick (a reset clears it).
                self.board.live.lock().unwrap().current = None;
                let (chip, progress, status, live) = (
                    self.board.chip.clone(),
                    self.board.progress.clone(),
                    self.board.status.clone(),
                    self.board.live.clone(),
                );
                let period = (period_us > 0).then(|| Duration::from_micros(period_us as u64));
                let control = self.control.clone();
                self.board.run = Some(std::thread::spawn(move || {
                    let mut chip = chip.lock().unwrap();
                    chip.traces = control.traces.lock().unwrap().is_some().then(Vec::new);
                    let outcome = chip.run(period, &progress, &live);
                    if let (Some(traces), Some(kept)) = (chip.traces.take(), control.traces.lock().unwrap().as_mut()) {
                        *kept = traces;
                    }
                    drop(chip);
                    let mut s = status.lock().unwrap();
                    s.ticks = progress.ticks.load(Ordering::SeqCst);
                    s.deadline_misses = progress.deadline_misses.load(Ordering::SeqCst);
                    s.network = network_of(&progress);
                    s.load = *progress.tick_load.lock().unwrap();
                    match outcome {
                        Ok(()) => s.state = RunState::Done,
                        Err(e) => {
                            s.state = RunState::Failed;
                            s.error = e.to_string();
                        }
                    }
                }));
                (Code::Ok, Vec::new())
            }
            Opcode::Status => {
                let mut status = self.board.status.lock().unwrap().clone();
                if status.state == RunState::Running {
                    status.ticks = self.board.progress.ticks.load(Ordering::SeqCst);
                    status.deadline_misses = self.board.progress.deadline_misses.load(Ordering::SeqCst);
                    status.network = network_of(&self.board.progress);
                    status.load = *self.board.progress.tick_load.lock().unwrap();
                }
                (Code::Ok, status.encode())
            }
            Opcode::Stop => {
                self.board.progress.stop.store(true, Ordering::SeqCst);
                (Code::Ok, Vec::new())
            }
            Opcode::Reset => {
                self.memory_lost();
                (Code::Ok, Vec::new())
            }
            Opcode::Prepare => {
                self.board.halt();
                let chip = self.board.chip.clone();
                chip.lock().unwrap().active.fill(false);
                self.board = Board::with(chip);
                (Code::Ok, self.memory.encode().to_vec())
            }
            Opcode::LiveOutput => {
                let Some(port) = f.u16() else { return malformed() };
                self.board.live.lock().unwrap().output = (port != 0).then(|| SocketAddr::new(peer.ip(), port));
                (Code::Ok, Vec::new())
            }
            Opcode::Inject => {
                let Some(tick) = f.u32() else { return malformed() };
                let Some(spikes) = crate::protocol::parse_pe_spikes(&mut f) else { return malformed() };
                let mut live = self.board.live.lock().unwrap();
                let tick = if tick == crate::protocol::NEXT_TICK { live.next_tick() } else { tick };
                if tick < live.next_tick() {
                    return refused(&format!("late: tick {tick} has already started"));
                }
                for (key, neurons) in spikes {
                    live.injections.extend(neurons.into_iter().map(|n| (tick, key, n)));
                }
                (Code::Ok, tick.to_le_bytes().to_vec())
            }
            Opcode::Silence => {
                let Some(tick) = f.u32() else { return malformed() };
                let mut keys = Vec::new();
                while !f.0.is_empty() {
                    let Some(key) = f.u32() else { return malformed() };
                    keys.push(key);
                }
                let mut live = self.board.live.lock().unwrap();
                if tick < live.next_tick() {
                    return refused(&format!("late: tick {tick} has already started"));
                }
                live.silenced.extend(keys.into_iter().map(|key| (tick, key)));
                (Code::Ok, Vec::new())
            }
            Opcode::Grant => {
                let Some(tick) = f.u32() else { return malformed() };
                let mut live = self.board.live.lock().unwrap();
                live.granted = Some(live.granted.map_or(tick, |g| g.max(tick)));
                (Code::Ok, Vec::new())
            }
            Opcode::LiveSpikes => malformed(),
        }
    }
}
