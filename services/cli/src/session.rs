//! `s2 session open | run | status | list | close`: a runner held for many short runs.

use crate::client::{follow, ServiceArgs};
use crate::run::read_job;
use anyhow::{bail, Result};
use clap::{Args, Subcommand};
use s2_client::JobService;
use s2_proto::service::{SessionRequest, SessionState, SessionStatus, Submission, Target};
use std::path::PathBuf;
use std::time::{Duration, Instant};

#[derive(Subcommand)]
pub(crate) enum SessionCommand {
    /// Ask for a session and print its id; with --wait, once it holds its runner.
    Open(OpenArgs),
    /// Run a job in a session: at once on the runner it holds. Prints the job's id.
    Run(RunArgs),
    /// A session's state, time held and runs.
    Status(IdArgs),
    /// Your sessions (an admin's: everyone's).
    List(ListArgs),
    /// Close a session (an admin: end anyone's).
    Close(IdArgs),
}

#[derive(Args)]
pub(crate) struct OpenArgs {
    /// Where its runs go: `board`, `sim`, `any` or `board:NAME`.
    #[arg(long, default_value = "board")]
    target: Target,
    /// Longest hold once granted, in seconds (default: the service's longest, one hour unless
    /// configured).
    #[arg(long)]
    limit_s: Option<f64>,
    /// It closes after this long without a run, in seconds (default 300).
    #[arg(long)]
    idle_s: Option<f64>,
    /// Its place among your jobs, as a job's priority.
    #[arg(long, default_value_t = 0)]
    priority: i32,
    /// Wait until it holds its runner (at most this many seconds).
    #[arg(long)]
    wait: Option<f64>,
    #[command(flatten)]
    service: ServiceArgs,
}

#[derive(Args)]
pub(crate) struct RunArgs {
    /// The session.
    session: String,
    /// Job file (JSON), or `-` for standard input.
    job: PathBuf,
    /// Stream the spikes as they come, then fetch the result.
    #[arg(long)]
    follow: bool,
    /// With --follow: write the result here (JSON).
    #[arg(long)]
    out: Option<PathBuf>,
    #[command(flatten)]
    service: ServiceArgs,
}

#[derive(Args)]
pub(crate) struct IdArgs {
    id: String,
    #[command(flatten)]
    service: ServiceArgs,
}

#[derive(Args)]
pub(crate) struct ListArgs {
    /// Closed sessions too.
    #[arg(long)]
    closed: bool,
    #[command(flatten)]
    service: ServiceArgs,
}

fn millis(seconds: Option<f64>, flag: &str) -> Result<Option<u64>> {
    match seconds {
        Some(s) if !(s.is_finite() && s > 0.0) => bail!("{flag}: {s} is not a positive number of seconds"),
        Some(s) => Ok(Some((s * 1e3).round() as u64)),
        None => Ok(None),
    }
}

fn describe(s: &SessionStatus) -> String {
    let ended = s.ended.map(|e| format!(" ({})", e.name())).unwrap_or_default();
    let on = s.runs_on.map(|on| format!(" on {on}")).unwrap_or_default();
    format!(
        "{} {}{ended}{on}: held {:.1} s of {:.1} s (runs {:.1} s), {} runs, closes after {:.1} s idle",
        s.id,
        s.state.name(),
        s.held_ms as f64 / 1e3,
        s.limit_ms as f64 / 1e3,
        s.run_ms as f64 / 1e3,
        s.runs,
        s.idle_ms as f64 / 1e3
    )
}

pub(crate) fn run(command: SessionCommand) -> Result<()> {
    match command {
        SessionCommand::Open(args) => {
            let client = args.service.http_client(Some(args.target))?;
            let request = SessionRequest {
                target: args.target,
                limit_ms: millis(args.limit_s, "--limit-s")?,
                idle_ms: millis(args.idle_s, "--idle-s")?,
                priority: args.priority,
            };
            let mut status = client.open_session(&request)?;
            say!("{}", status.id);
            if let Some(wait) = millis(args.wait, "--wait")? {
                let deadline = Instant::now() + Duration::from_millis(wait);
                while status.state == SessionState::Queued {
                    if Instant::now() > deadline {
                        bail!("session {} is still queued after {wait} ms (it stays queued)", status.id);
                    }
                    std::thread::sleep(Duration::from_millis(100));
                    status = client.session(&status.id)?;
                }
                eprintln!("{}", describe(&status));
                if status.state == SessionState::Closed {
                    bail!("session {} closed before it opened", status.id);
                }
            }
        }
        SessionCommand::Run(args) => {
            let client = args.service.http_client(None)?;
            let submission = Submission {
                session: Some(args.session.clone()),
                ..Submission::new(Target::Any, read_job(&args.job)?)
            };
            let status = client.submit(&submission)?;
            say!("{}", status.id);
            if args.follow {
                follow(&client, &status, args.out.as_deref())?;
            }
        }
        SessionCommand::Status(args) => say!("{}", describe(&args.service.http_client(None)?.session(&args.id)?)),
        SessionCommand::List(args) => {
            for session in args.service.http_client(None)?.sessions(args.closed)? {
                say!("{}", describe(&session));
            }
        }
        SessionCommand::Close(args) => say!("{}", describe(&args.service.http_client(None)?.close_session(&args.id)?)),
    }
    Ok(())
}
