//! The PE program on an emulated Cortex-M4F: cross-compiles `firmware/` with the GNU Arm Embedded
//! toolchain and replays [`PeTrace`]s on QEMU's mps2-an386 board (`firmware/m4/harness.c`), so
//! that every hardware-layer call of the Arm build can be compared with the native one, and
//! counts the instructions of every event.
//!
//! Needs `arm-none-eabi-gcc` (Debian: gcc-arm-none-eabi, libnewlib-arm-none-eabi), `make` and
//! `qemu-system-arm` at run time; [`M4Error::Missing`] names the packages.

use crate::firmware::{BootError, DramWrite, Event, PeTrace, TickOutput};
use crate::image::{self, Body};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

/// The Debian packages the Arm build and its emulation need.
pub const PACKAGES: &str = "gcc-arm-none-eabi libnewlib-arm-none-eabi qemu-system-arm make";

/// The firmware's files, as the build writes them out.
const SOURCES: [(&str, &str); 7] = [
    ("s2pe.c", include_str!("../firmware/s2pe.c")),
    ("s2pe.h", include_str!("../firmware/s2pe.h")),
    ("hal.h", include_str!("../firmware/hal.h")),
    ("Makefile", include_str!("../firmware/Makefile")),
    ("PORTING.md", include_str!("../firmware/PORTING.md")),
    ("m4/harness.c", include_str!("../firmware/m4/harness.c")),
    ("m4/m4.ld", include_str!("../firmware/m4/m4.ld")),
];

/// Instructions the chip's hardware layer spends to send a multicast packet: a check that the
/// communication controller's queue has room and a store of the key to its transmit register,
/// as SpiNNaker's runtime does (`spin1_send_mc_packet`). The harness's own layer, which writes
/// every call out through semihosting, is not counted; this is counted in its place.
pub const HAL_SEND_INSTRUCTIONS: u64 = 4;
/// Instructions the chip's hardware layer spends to start a DMA transfer (a DRAM write or a
/// live-stream copy): the source, destination, length and control words stored to the DMA
/// controller's registers, with the addresses formed.
pub const HAL_DMA_INSTRUCTIONS: u64 = 10;

/// Why the Arm build or its emulation failed.
#[derive(Debug, thiserror::Error)]
pub enum M4Error {
    /// A tool is not installed.
    #[error("`{tool}` is not installed; the Arm build of the PE program needs the Debian packages {PACKAGES}")]
    Missing {
        /// The command that was not found.
        tool: &'static str,
    },
    /// A file could not be written or read.
    #[error("{what}: {source}")]
    Io {
        /// What was being done.
        what: String,
        /// The error.
        source: std::io::Error,
    },
    /// A tool exited with failure.
    #[error("`{command}` failed: {output}")]
    Failed {
        /// The command line.
        command: String,
        /// What it printed.
        output: String,
    },
    /// QEMU ran longer than allowed and was killed.
    #[error("the emulated Cortex-M4F ran past {0:?} and was stopped")]
    Timeout(Duration),
    /// The harness's output does not follow the traces.
    #[error("the harness's output is malformed: {0}")]
    Malformed(&'static str),
}

fn io(what: impl Into<String>) -> impl FnOnce(std::io::Error) -> M4Error {
    let what = what.into();
    move |source| M4Error::Io { what, source }
}

/// Run `program` with `args` in `dir`, its output captured.
fn run_tool(tool: &'static str, args: &[&str], dir: &Path) -> Result<String, M4Error> {
    let output =
        Command::new(tool).args(args).current_dir(dir).stdin(Stdio::null()).output().map_err(|e| match e.kind() {
            std::io::ErrorKind::NotFound => M4Error::Missing { tool },
            _ => M4Error::Io { what: format!("running {tool}"), source: e },
        })?;
    let text = String::from_utf8_lossy(&output.stdout).into_owned() + &String::from_utf8_lossy(&output.stderr);
    match output.status.success() {
        true => Ok(text),
        false => Err(M4Error::Failed { command: format!("{tool} {}", args.join(" ")), output: text }),
    }
}

/// Check that every tool of the Arm build and its emulation is installed.
pub fn require_tools() -> Result<(), M4Error> {
    let here = Path::new(".");
    run_tool("arm-none-eabi-gcc", &["--version"], here)?;
    run_tool("make", &["--version"], here)?;
    run_tool("qemu-system-arm", &["--version"], here)?;
    Ok(())
}

/// What the PE program takes of a PE's SRAM in its Arm build.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ProgramSize {
    /// Code and read-only data: the program and the C library routines it calls.
    pub code: usize,
    /// Initialised data.
    pub data: usize,
    /// Zeroed data.
    pub bss: usize,
    /// Stack: the sum of every function's frame (`-fstack-usage`), more than its deepest chain.
    pub stack: usize,
}

impl ProgramSize {
    /// Bytes of SRAM the program needs: code, data, bss and stack.
    pub fn total(&self) -> usize {
        self.code + self.data + self.bss + self.stack
    }
}

/// The firmware cross-compiled in a directory of its own.
pub struct Firmware {
    dir: PathBuf,
}

impl Firmware {
    /// Write the firmware's sources into `dir` and cross-compile them (`make`).
    pub fn build(dir: &Path) -> Result<Firmware, M4Error> {
        for (name, text) in SOURCES {
            let path = dir.join(name);
            std::fs::create_dir_all(path.parent().unwrap()).map_err(io(format!("creating {}", dir.display())))?;
            std::fs::write(&path, text).map_err(io(format!("writing {}", path.display())))?;
        }
        run_tool("make", &["--no-print-directory"], dir)?;
        Ok(Firmware { dir: dir.to_path_buf() })
    }

    /// The directory of the sources; the build's outputs are in its `build/`.
    pub fn dir(&self) -> &Path {
        &self.dir
    }

    /// The PE program as an Arm object, to link with a board port's runtime and hardware layer.
    pub fn object(&self) -> PathBuf {
        self.dir.join("build/s2pe.o")
    }

    /// Code, data and stack of the program (`build/s2pe-alone.elf`, `build/s2pe.su`).
    pub fn size(&self) -> Result<ProgramSize, M4Error> {
        let berkeley = run_tool("arm-none-eabi-size", &["build/s2pe-alone.elf"], &self.dir)?;
        let numbers: Vec<usize> = berkeley
            .lines()
            .nth(1)
            .ok_or(M4Error::Malformed("arm-none-eabi-size printed no sizes"))?
            .split_whitespace()
            .take(3)
            .map(|n| n.parse().map_err(|_| M4Error::Malformed("arm-none-eabi-size printed a non-number")))
            .collect::<Result<_, _>>()?;
        let usage = std::fs::read_to_string(self.dir.join("build/s2pe.su")).map_err(io("reading build/s2pe.su"))?;
        let stack = usage.lines().filter_map(|line| line.split('\t').nth(1)?.parse::<usize>().ok()).sum();
        match numbers[..] {
            [code, data, bss] => Ok(ProgramSize { code, data, bss, stack }),
            _ => Err(M4Error::Malformed("arm-none-eabi-size printed too few sizes")),
        }
    }

    /// Every fused multiply-add instruction (`vfma`, `vfms`, `vfnma`, `vfnms`) in the program's
    /// disassembly: MODEL.md allows none. (`vmla`/`vmls` round the product first, like a
    /// multiply then an add, and are allowed.)
    pub fn fused_multiply_adds(&self) -> Result<Vec<String>, M4Error> {
        let listing = run_tool("arm-none-eabi-objdump", &["-d", "build/s2pe.o"], &self.dir)?;
        Ok(listing
            .lines()
            .filter(|line| {
                line.split_whitespace()
                    .any(|word| ["vfma", "vfms", "vfnma", "vfnms"].iter().any(|f| word.starts_with(f)))
            })
            .map(str::to_owned)
            .collect())
    }

    /// Replay `traces` on the emulated Cortex-M4F (one QEMU run for all), stopped after `timeout`.
    /// Each run has a folder of its own for the harness's files, so runs may overlap.
    pub fn run(&self, traces: &[PeTrace], timeout: Duration) -> Result<M4Run, M4Error> {
        static RUNS: std::sync::atomic::AtomicU64 = std::sync::atomic::AtomicU64::new(0);
        let number = RUNS.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
        let dir = self.dir.join(format!("run-{}-{number}", std::process::id()));
        std::fs::create_dir_all(&dir).map_err(io(format!("creating {}", dir.display())))?;
        let run = self.run_in(&dir, traces, timeout);
        if run.is_ok() {
            let _ = std::fs::remove_dir_all(&dir);
        }
        run
    }

    fn run_in(&self, dir: &Path, traces: &[PeTrace], timeout: Duration) -> Result<M4Run, M4Error> {
        std::fs::write(dir.join("trace.bin"), encode_traces(traces)).map_err(io("writing trace.bin"))?;
        // QEMU's messages go to a file: a pipe nobody reads while it runs could fill and stall it.
        let messages = std::fs::File::create(dir.join("qemu.log")).map_err(io("creating qemu.log"))?;
        let mut child = Command::new("qemu-system-arm")
            .args(["-M", "mps2-an386", "-nographic", "-monitor", "none", "-serial", "null"])
            .args(["-semihosting-config", "enable=on,target=native", "-icount", "shift=0"])
            .arg("-kernel")
            .arg(self.dir.join("build/s2pe-m4.elf"))
            .current_dir(dir)
            .stdin(Stdio::null())
            .stdout(Stdio::null())
            .stderr(messages)
            .spawn()
            .map_err(|e| match e.kind() {
                std::io::ErrorKind::NotFound => M4Error::Missing { tool: "qemu-system-arm" },
                _ => M4Error::Io { what: "starting qemu-system-arm".into(), source: e },
            })?;
        let started = Instant::now();
        let status = loop {
            if let Some(status) = child.try_wait().map_err(io("waiting for qemu-system-arm"))? {
                break status;
            }
            if started.elapsed() > timeout {
                let _ = child.kill();
                let _ = child.wait();
                return Err(M4Error::Timeout(timeout));
            }
            std::thread::sleep(Duration::from_millis(5));
        };
        if !status.success() {
            let output = std::fs::read_to_string(dir.join("qemu.log")).unwrap_or_default();
            return Err(M4Error::Failed {
                command: "qemu-system-arm (the harness stopped with an error)".into(),
                output,
            });
        }
        let bytes = std::fs::read(dir.join("m4.bin")).map_err(io("reading m4.bin"))?;
        decode_run(&bytes, traces)
    }
}

const TRACE_MAGIC: u32 = u32::from_le_bytes(*b"S2TR");
const OUTPUT_MAGIC: u32 = u32::from_le_bytes(*b"S2M4");

/// The harness's input: per PE its index, SRAM words and events (`firmware/m4/harness.c`).
pub fn encode_traces(traces: &[PeTrace]) -> Vec<u8> {
    let mut words = vec![TRACE_MAGIC, traces.len() as u32];
    for trace in traces {
        words.extend([trace.pe as u32, trace.sram.len() as u32]);
        words.extend_from_slice(&trace.sram);
        words.push(trace.events.len() as u32);
        words.extend(trace.events.iter().flat_map(|e| e.words()));
    }
    bytemuck::cast_slice(&words).to_vec()
}

/// One PE's replay on the Cortex-M4F.
#[derive(Debug, Clone, PartialEq)]
pub struct M4Pe {
    /// The PE's index on the chip.
    pub pe: u16,
    /// The program's boot check.
    pub boot: Result<(), BootError>,
    /// The hardware-layer calls of each tick, as [`PeTrace::ticks`] holds the native ones.
    pub ticks: Vec<TickOutput>,
    /// Instructions of each event, in the trace's order: the program's own, counted, and its
    /// hardware-layer calls at the chip's cost (`HAL_SEND_INSTRUCTIONS`, `HAL_DMA_INSTRUCTIONS`).
    pub instructions: Vec<u64>,
}

/// A replay of traces on the Cortex-M4F.
#[derive(Debug, Clone, PartialEq)]
pub struct M4Run {
    /// Instructions per count of the harness's counter, measured on a loop of known length.
    pub instructions_per_count: u64,
    /// Each PE, in the traces' order.
    pub pes: Vec<M4Pe>,
}

impl M4Run {
    /// The first PE whose Arm run differs from its native trace — its index and the first
    /// differing tick (None: it did not boot, or ran a different number of ticks) — if any.
    pub fn first_difference(&self, traces: &[PeTrace]) -> Option<(u16, Option<usize>)> {
        traces.iter().zip(&self.pes).find_map(|(trace, pe)| {
            let tick = trace.ticks.iter().zip(&pe.ticks).position(|(native, arm)| native != arm);
            match (&pe.boot, tick) {
                (Ok(()), None) if pe.ticks.len() == trace.ticks.len() => None,
                (Ok(()), Some(tick)) => Some((trace.pe, Some(tick))),
                _ => Some((trace.pe, None)),
            }
        })
    }
}

struct Words<'a>(std::slice::Iter<'a, u32>);

impl Words<'_> {
    fn next(&mut self) -> Result<u32, M4Error> {
        self.0.next().copied().ok_or(M4Error::Malformed("it ends early"))
    }
    fn take(&mut self, n: usize) -> Result<Vec<u32>, M4Error> {
        (0..n).map(|_| self.next()).collect()
    }
}

fn decode_run(bytes: &[u8], traces: &[PeTrace]) -> Result<M4Run, M4Error> {
    if !bytes.len().is_multiple_of(4) {
        return Err(M4Error::Malformed("not whole words"));
    }
    let words: Vec<u32> = bytes.chunks_exact(4).map(|c| u32::from_le_bytes(c.try_into().unwrap())).collect();
    let mut w = Words(words.iter());
    if w.next()? != OUTPUT_MAGIC {
        return Err(M4Error::Malformed("no magic"));
    }
    let (counts, instructions) = (w.next()? as u64, w.next()? as u64);
    let instructions_per_count = (instructions + counts / 2) / counts.max(1);
    let mut pes = Vec::new();
    for trace in traces {
        if w.next()? != trace.pe as u32 {
            return Err(M4Error::Malformed("a PE out of the traces' order"));
        }
        let boot = BootError::check(w.next()? as i32);
        let (mut ticks, mut costs) = (Vec::new(), Vec::new());
        for event in trace.events.iter().filter(|_| boot.is_ok()) {
            let mut out = TickOutput::default();
            let mut layer = 0u64;
            loop {
                match w.next()? {
                    tag if tag == b'S' as u32 => {
                        out.spikes.push(w.next()?);
                        layer += HAL_SEND_INSTRUCTIONS;
                    }
                    tag if tag == b'D' as u32 => {
                        layer += HAL_DMA_INSTRUCTIONS;
                        let address = w.next()? as u64 | (w.next()? as u64) << 32;
                        let len = w.next()? as usize;
                        let data = w.take(len / 4)?;
                        out.dram.push(DramWrite { address, start: out.dram_bytes.len(), len });
                        out.dram_bytes.extend_from_slice(bytemuck::cast_slice(&data));
                    }
                    tag if tag == b'L' as u32 => {
                        let _key = w.next()?;
                        layer += HAL_DMA_INSTRUCTIONS;
                        let count = w.next()? as usize;
                        out.live = Some(w.take(count)?);
                    }
                    tag if tag == b'E' as u32 => break,
                    _ => return Err(M4Error::Malformed("unknown record")),
                }
            }
            let own = (w.next()? as i32).max(0) as u64 * instructions_per_count;
            costs.push(own + layer);
            if *event == Event::Tick {
                ticks.push(out);
            }
        }
        pes.push(M4Pe { pe: trace.pe, boot, ticks, instructions: costs });
    }
    if w.0.next().is_some() {
        return Err(M4Error::Malformed("words after the last PE"));
    }
    Ok(M4Run { instructions_per_count, pes })
}

/// The instructions of every PE's tick periods and what sets the chip's tick.
#[derive(Debug, Clone, PartialEq)]
pub struct Timing {
    /// Per tick, the instructions of the slowest PE in that tick's period: the host messages
    /// for the tick, the tick itself and the packets it received from the tick's spikes.
    pub slowest_per_tick: Vec<u64>,
    /// Packets received, over every PE.
    pub packets: u64,
    /// Instructions of those packets.
    pub packet_instructions: u64,
    /// Per neuron model (by its code) on the run's neuron PEs: the model, the instructions of
    /// their ticks and the neuron updates those ticks made (neurons × ticks).
    pub updates: BTreeMap<u8, (s2_proto::Model, u64, u64)>,
}

impl Timing {
    /// Sum the replay's event costs into tick periods.
    pub fn of(traces: &[PeTrace], run: &M4Run) -> Timing {
        let ticks = traces.iter().map(|t| t.ticks.len()).max().unwrap_or(0);
        let mut slowest_per_tick = vec![0u64; ticks];
        let (mut packets, mut packet_instructions) = (0u64, 0u64);
        let mut updates = BTreeMap::new();
        for (trace, pe) in traces.iter().zip(&run.pes) {
            let mut periods: Vec<u64> = Vec::with_capacity(ticks);
            let (mut ahead, mut ticking) = (0u64, 0u64);
            for (event, &cost) in trace.events.iter().zip(&pe.instructions) {
                match event {
                    Event::Inject(_) | Event::Silence(_) => ahead += cost,
                    Event::Tick => {
                        ticking += cost;
                        periods.push(std::mem::take(&mut ahead) + cost);
                    }
                    Event::Packet(_) => {
                        packets += 1;
                        packet_instructions += cost;
                        if let Some(last) = periods.last_mut() {
                            *last += cost;
                        }
                    }
                }
            }
            if let Ok(image) = image::decode(bytemuck::cast_slice(&trace.sram)) {
                if let Body::Neurons { model, .. } = *image.body {
                    let entry = updates.entry(model.definition().code).or_insert((model, 0, 0));
                    entry.1 += ticking;
                    entry.2 += periods.len() as u64 * image.neurons as u64;
                }
            }
            for (slowest, &period) in slowest_per_tick.iter_mut().zip(&periods) {
                *slowest = (*slowest).max(period);
            }
        }
        Timing { slowest_per_tick, packets, packet_instructions, updates }
    }

    /// Per neuron model, the mean instructions of a neuron update: a neuron PE's tick (its
    /// neurons' updates, sending and recording its spikes) over its neurons.
    pub fn per_neuron_update(&self) -> impl Iterator<Item = (s2_proto::Model, f64)> + '_ {
        self.updates.values().filter(|(_, _, n)| *n > 0).map(|&(m, cost, n)| (m, cost as f64 / n as f64))
    }

    /// Mean instructions of a received packet (None if no packet arrived).
    pub fn per_packet(&self) -> Option<f64> {
        (self.packets > 0).then(|| self.packet_instructions as f64 / self.packets as f64)
    }

    /// Mean over ticks of the slowest PE's instructions: what sets the tick.
    pub fn mean_slowest(&self) -> f64 {
        self.slowest_per_tick.iter().sum::<u64>() as f64 / self.slowest_per_tick.len().max(1) as f64
    }

    /// The slowest tick period of the run.
    pub fn max_slowest(&self) -> u64 {
        self.slowest_per_tick.iter().copied().max().unwrap_or(0)
    }
}
