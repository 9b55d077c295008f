//! `s2`: the s2gate command line.

/// Print a line on stdout. A closed pipe (`s2 … | head`) ends the program quietly, as Unix
/// tools do, instead of panicking.
macro_rules! say {
    ($($arg:tt)*) => {{
        use std::io::Write;
        if let Err(error) = writeln!(std::io::stdout(), $($arg)*) {
            if error.kind() == std::io::ErrorKind::BrokenPipe {
                std::process::exit(0);
            }
            eprintln!("error: writing to stdout: {error}");
            std::process::exit(1);
        }
    }};
}

mod board;
mod client;
mod demo;
mod live;
mod nir;
mod plot;
mod router;
mod run;
mod seqgen;
mod session;

use anyhow::Result;
use clap::{Parser, Subcommand};
use std::process::ExitCode;

#[derive(Parser)]
#[command(name = "s2", version, about = "s2gate: SpiNNaker2 jobs on the board or its bit-exact CPU twin")]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Run a job locally on the CPU and write its results.
    Run(run::RunArgs),
    /// Check a job and print every problem with the path of the offending field.
    Validate(run::ValidateArgs),
    /// The paper's spiking sequence generator: design, decode, tune, fit.
    #[command(subcommand)]
    Seqgen(seqgen::SeqGenCommand),
    /// The board path: run on an (emulated) SpiNNaker2 board, size networks for the chip.
    #[command(subcommand)]
    Board(board::BoardCommand),
    /// Start the local stack, run the sequence generator on the board and the sim, compare.
    Demo(demo::DemoArgs),
    /// Submit a job to a service (the gateway or the simulation service).
    Submit(client::SubmitArgs),
    /// Sessions: a runner held for many short runs that start at once.
    #[command(subcommand)]
    Session(session::SessionCommand),
    /// A job's state and history.
    Status(client::IdArgs),
    /// Cancel a queued or running job.
    Cancel(client::IdArgs),
    /// The jobs a service knows.
    Queue(client::QueueArgs),
    /// The lab: every service sharing the job store (its state, board, what it takes), then
    /// the queue.
    Lab(client::QueueArgs),
    /// Run a live job over zenoh: inputs from JSON lines as they come, spikes and polar states
    /// out as JSON lines.
    Live(live::LiveArgs),
    /// Stream a job's spike batches (NDJSON), live and replayed.
    Spikes(client::SpikesArgs),
    /// A completed job's result.
    Result(client::ResultArgs),
    /// Admin: pause, resume or drain the queue; quarantine or release the board.
    Admin(client::AdminArgs),
    /// Make a new bearer token and print its tokens-file entry.
    Token(client::TokenArgs),
    /// The lab's zenoh router in this process (zenohd's engine; deploy/zenoh-router*.json5).
    Router(router::RouterArgs),
    /// NIR graphs to and from jobs (through the Python package `s2gate`, `$S2_PYTHON`).
    Nir(nir::NirArgs),
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    let outcome: Result<ExitCode> = match cli.command {
        Command::Run(args) => run::run(args).map(|()| ExitCode::SUCCESS),
        Command::Router(args) => router::router(args).map(|()| ExitCode::SUCCESS),
        Command::Validate(args) => run::validate(args),
        Command::Seqgen(command) => seqgen::run(command).map(|()| ExitCode::SUCCESS),
        Command::Board(command) => board::run(command).map(|()| ExitCode::SUCCESS),
        Command::Demo(args) => demo::run(&args).map(|()| ExitCode::SUCCESS),
        Command::Submit(args) => client::submit(&args).map(|()| ExitCode::SUCCESS),
        Command::Session(command) => session::run(command).map(|()| ExitCode::SUCCESS),
        Command::Status(args) => client::status(&args).map(|()| ExitCode::SUCCESS),
        Command::Cancel(args) => client::cancel(&args).map(|()| ExitCode::SUCCESS),
        Command::Queue(args) => client::queue(&args).map(|()| ExitCode::SUCCESS),
        Command::Lab(args) => client::lab(&args).map(|()| ExitCode::SUCCESS),
        Command::Live(args) => live::live(&args).map(|()| ExitCode::SUCCESS),
        Command::Spikes(args) => client::spikes(&args).map(|()| ExitCode::SUCCESS),
        Command::Result(args) => client::result(&args).map(|()| ExitCode::SUCCESS),
        Command::Admin(args) => client::admin(&args).map(|()| ExitCode::SUCCESS),
        Command::Token(args) => client::token(&args).map(|()| ExitCode::SUCCESS),
        Command::Nir(args) => nir::run(&args),
    };
    match outcome {
        Ok(code) => code,
        Err(error) => {
            eprintln!("error: {error:#}");
            ExitCode::FAILURE
        }
    }
}
