//! `s2-board-emu`: an emulated SpiNNaker2 board on UDP. The gateway and `s2 board` talk to it
//! with the same transceiver protocol they would use for hardware.

use s2_board::board::BoardKind;
use s2_board::server::{spawn_board, Faults};
use std::net::SocketAddr;
use std::process::ExitCode;
use std::time::Duration;

fn usage() -> String {
    let names: Vec<&str> = BoardKind::ALL.iter().map(|k| k.name()).collect();
    format!(
        "usage: s2-board-emu [--listen ADDR] [--chips {}] [--drop P] [--duplicate P] [--reorder P] [--corrupt P] [--delay P] [--delay-ms MS] [--seed N]

Serves the s2gate transceiver protocol on UDP at ADDR (default 127.0.0.1:17893; port 0 picks a
free port), as a board of {} (default: 1). The fault options make it drop, duplicate, reorder,
corrupt or delay datagrams with probability P, for testing. It prints the address it listens
on, then runs until killed.",
        names.join("|"),
        BoardKind::listed()
    )
}

fn parse(args: &[String]) -> Result<(SocketAddr, Faults, BoardKind), String> {
    let mut listen: SocketAddr = "127.0.0.1:17893".parse().unwrap();
    let mut chips = BoardKind::OneChip;
    let mut faults = Faults { delay_for: Duration::from_millis(5), ..Faults::default() };
    let mut it = args.iter();
    while let Some(flag) = it.next() {
        if flag == "--help" || flag == "-h" {
            return Err(usage());
        }
        let value = it.next().ok_or_else(|| format!("{flag} needs a value\n\n{}", usage()))?;
        let probability = || -> Result<f64, String> {
            value
                .parse::<f64>()
                .ok()
                .filter(|p| (0.0..=1.0).contains(p))
                .ok_or_else(|| format!("{flag}: {value:?} is not a probability in [0, 1]"))
        };
        match flag.as_str() {
            "--listen" => {
                listen =
                    value.parse().map_err(|_| format!("--listen: {value:?} is not an address like 127.0.0.1:17893"))?;
            }
            "--chips" => chips = BoardKind::parse(value).map_err(|e| format!("--chips: {e}"))?,
            "--drop" => faults.drop = probability()?,
            "--duplicate" => faults.duplicate = probability()?,
            "--reorder" => faults.reorder = probability()?,
            "--corrupt" => faults.corrupt = probability()?,
            "--delay" => faults.delay = probability()?,
            "--delay-ms" => {
                faults.delay_for =
                    Duration::from_millis(value.parse().map_err(|_| format!("--delay-ms: {value:?} is not a number"))?);
            }
            "--seed" => faults.seed = value.parse().map_err(|_| format!("--seed: {value:?} is not a number"))?,
            _ => return Err(format!("unknown option {flag}\n\n{}", usage())),
        }
    }
    Ok((listen, faults, chips))
}

fn main() -> ExitCode {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let (listen, faults, chips) = match parse(&args) {
        Ok(parsed) => parsed,
        Err(message) => {
            eprintln!("{message}");
            return ExitCode::from(2);
        }
    };
    match spawn_board(listen, faults, chips) {
        Ok(board) => {
            // The address ends the line: scripts take its last word.
            println!("s2-board-emu: a board of {}, listening on udp/{}", chips.describe(), board.addr());
            loop {
                std::thread::park();
            }
        }
        Err(error) => {
            eprintln!("error: cannot listen on udp/{listen}: {error}");
            ExitCode::FAILURE
        }
    }
}
