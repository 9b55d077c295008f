//! `s2 board`: run jobs on a board (the emulator by default) and size networks for the chip.

use crate::plot;
use crate::run::{read_job, OutputArgs};
use anyhow::{Context, Result};
use clap::{Args, Subcommand};
use s2_board::host::run_job;
use s2_board::mapper::{map, MapError, MapOptions, StimulusMode};
use s2_board::server::{spawn, EmulatorHandle, Faults};
use s2_board::transceiver::Transceiver;
use s2_engine::seqgen::{design, SeqGenParams};
use std::net::SocketAddr;
use std::path::PathBuf;
use std::time::Duration;

#[derive(Subcommand)]
pub(crate) enum BoardCommand {
    /// Map, load, run and read back a job on a board.
    Run(BoardRunArgs),
    /// Largest sequence generator (WTA nodes) that maps on one chip, per step count.
    MaxSize(MaxSizeArgs),
    /// What the board reports about itself.
    Info(InfoArgs),
}

#[derive(Args)]
pub(crate) struct BoardRunArgs {
    /// Job file (JSON), or `-` for standard input.
    job: PathBuf,
    /// The board's transceiver address; without it an emulated board is started in-process.
    #[arg(long)]
    board: Option<SocketAddr>,
    /// Store every source spike in SRAM instead of generating it on the chip.
    #[arg(long)]
    stored: bool,
    /// Pace ticks to this many microseconds (default: free-running).
    #[arg(long)]
    tick_us: Option<u64>,
    #[command(flatten)]
    output: OutputArgs,
}

#[derive(Args)]
pub(crate) struct MaxSizeArgs {
    /// Step counts to size for.
    #[arg(long, value_delimiter = ',', default_value = "150,500,1000,5000")]
    steps: Vec<u32>,
    /// Print `[{"steps", "stimulus", "max_nodes"}]` as JSON.
    #[arg(long)]
    json: bool,
    /// Draw the largest size against the steps beside the paper's points (SVG).
    #[arg(long)]
    plot: Option<PathBuf>,
}

/// The paper's largest networks on one chip, (steps, WTA nodes), stimulus stored.
const PAPER_MAX_SIZE: [(u32, u32); 2] = [(150, 524), (5000, 35)];

#[derive(Args)]
pub(crate) struct InfoArgs {
    #[arg(long)]
    board: Option<SocketAddr>,
}

pub(crate) fn run(command: BoardCommand) -> Result<()> {
    match command {
        BoardCommand::Run(args) => board_run(&args),
        BoardCommand::MaxSize(args) => max_size(&args),
        BoardCommand::Info(args) => info(&args),
    }
}

/// Connect to `addr`, or start an emulated board on loopback and connect to it.
fn connect(addr: Option<SocketAddr>) -> Result<(Transceiver, Option<EmulatorHandle>)> {
    let (addr, emulator) = match addr {
        Some(addr) => (addr, None),
        None => {
            let emulator =
                spawn("127.0.0.1:0".parse().unwrap(), Faults::default()).context("starting the emulated board")?;
            (emulator.addr(), Some(emulator))
        }
    };
    Ok((Transceiver::open(addr).with_context(|| format!("opening a transceiver to {addr}"))?, emulator))
}

fn board_run(args: &BoardRunArgs) -> Result<()> {
    let job = read_job(&args.job)?;
    let (mut transceiver, _emulator) = connect(args.board)?;
    let options = MapOptions {
        stimulus: if args.stored { StimulusMode::Stored } else { StimulusMode::Procedural },
        ..MapOptions::default()
    };
    let period = args.tick_us.map(Duration::from_micros);
    let (result, run) = run_job(&mut transceiver, &crate::run::valid(job)?, &options, period, &mut |_| {})?;
    let t = run.times;
    eprintln!(
        "board: {} PEs, {} bytes loaded; map {:.1} ms, load {:.1} ms, run {:.1} ms, read {:.1} ms; {:.1} MB/s over the transceiver, {} retransmissions, {} deadline misses",
        run.pes,
        run.bytes_loaded,
        t.map.as_secs_f64() * 1e3,
        t.load.as_secs_f64() * 1e3,
        t.run.as_secs_f64() * 1e3,
        t.read.as_secs_f64() * 1e3,
        run.transfer.megabytes_per_second(),
        run.transfer.retransmissions,
        run.deadline_misses
    );
    args.output.emit(&result)
}

/// Whether the sequence generator with `nodes` maps for `steps`.
fn fits(nodes: u32, steps: u32, stimulus: StimulusMode) -> Result<bool> {
    let job = design(&SeqGenParams::sized(nodes, steps))?.job;
    match map(&crate::run::valid(job)?, &MapOptions { stimulus, ..MapOptions::default() }) {
        Ok(_) => Ok(true),
        Err(MapError::OverBudget { .. } | MapError::TooManyPes { .. }) => Ok(false),
        Err(other) => Err(other.into()),
    }
}

/// Grow N exponentially until mapping fails, then binary-search the boundary, as the paper did;
/// `trying` hears of each size tried.
fn largest(steps: u32, stimulus: StimulusMode, trying: &dyn Fn(u32)) -> Result<u32> {
    let fits = |nodes| {
        trying(nodes);
        fits(nodes, steps, stimulus)
    };
    if !fits(2)? {
        return Ok(0);
    }
    let (mut good, mut bad) = (2u32, 4u32);
    while fits(bad)? {
        good = bad;
        bad *= 2;
    }
    while bad - good > 1 {
        let mid = good + (bad - good) / 2;
        if fits(mid)? {
            good = mid;
        } else {
            bad = mid;
        }
    }
    Ok(good)
}

fn max_size(args: &MaxSizeArgs) -> Result<()> {
    use std::io::IsTerminal;
    // Each size is designed and mapped: a search takes seconds, so say where it is.
    let progress = std::io::stderr().is_terminal().then(indicatif::ProgressBar::new_spinner);
    let mut sizes = Vec::new();
    for &steps in &args.steps {
        for (name, mode) in [("stored", StimulusMode::Stored), ("procedural", StimulusMode::Procedural)] {
            let trying = |nodes: u32| {
                if let Some(bar) = &progress {
                    bar.set_message(format!("{steps} steps, {name} stimulus: mapping {nodes} WTA nodes"));
                    bar.tick();
                }
            };
            let nodes = largest(steps, mode, &trying)?;
            if !args.json {
                let line = format!("{steps:>6} steps  {name:<10}  max {nodes} WTA nodes");
                match &progress {
                    Some(bar) => bar.suspend(|| say!("{line}")),
                    None => say!("{line}"),
                }
            }
            sizes.push((steps, name, nodes));
        }
    }
    if let Some(bar) = progress {
        bar.finish_and_clear();
    }
    if let Some(path) = &args.plot {
        plot::write(path, &plot::max_size(&sizes, &PAPER_MAX_SIZE))?;
    }
    if args.json {
        let rows = sizes
            .iter()
            .map(|(steps, name, nodes)| serde_json::json!({"steps": steps, "stimulus": name, "max_nodes": nodes}));
        say!("{}", serde_json::Value::Array(rows.collect()));
    }
    Ok(())
}

fn info(args: &InfoArgs) -> Result<()> {
    let (mut transceiver, emulator) = connect(args.board)?;
    let info = transceiver.chip_info()?;
    let board = match (&emulator, args.board) {
        (Some(emulator), _) => format!("an emulated board started here (s2-board-emu, {})", emulator.addr()),
        (None, addr) => format!(
            "the board at {} (hardware or s2-board-emu: the protocol is the same)",
            addr.map_or(String::new(), |a| a.to_string())
        ),
    };
    say!(
        "{board}: {} PEs ({} for users), {} bytes of SRAM per PE, {} bytes of DRAM",
        info.pes_total,
        info.pes_user,
        info.sram_bytes_per_pe,
        info.dram_bytes
    );
    Ok(())
}
