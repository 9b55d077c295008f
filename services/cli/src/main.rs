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
mod plot;
mod run;
mod seqgen;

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
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    let outcome: Result<ExitCode> = match cli.command {
        Command::Run(args) => run::run(args).map(|()| ExitCode::SUCCESS),
        Command::Validate(args) => run::validate(args),
        Command::Seqgen(command) => seqgen::run(command).map(|()| ExitCode::SUCCESS),
        Command::Board(command) => board::run(command).map(|()| ExitCode::SUCCESS),
    };
    match outcome {
        Ok(code) => code,
        Err(error) => {
            eprintln!("error: {error:#}");
            ExitCode::FAILURE
        }
    }
}
