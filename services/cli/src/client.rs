//! `s2 submit | status | cancel | queue | spikes | result`: the services' HTTP API from the
//! command line, and the small blocking client behind them.

use crate::plot;
use crate::run::read_job;
use anyhow::{bail, Context, Result};
use clap::{Args, ValueEnum};
use s2_proto::service::{ApiError, JobStatus, Submission, Target};
use s2_proto::{codec, RunResult, SpikeBatch, StreamRecord};
use std::io::{BufRead, BufReader};
use std::path::PathBuf;

/// A client of one service's HTTP API.
pub struct Client {
    pub base: String,
}

fn api_error(error: ureq::Error) -> anyhow::Error {
    match error {
        ureq::Error::Status(code, response) => {
            let text = response.into_string().unwrap_or_default();
            match serde_json::from_str::<ApiError>(&text) {
                Ok(e) => match e.field {
                    Some(field) => anyhow::anyhow!("{} ({code}, {}, field {field}): {}", e.code, code, e.message),
                    None => anyhow::anyhow!("{} ({code}): {}", e.code, e.message),
                },
                Err(_) => anyhow::anyhow!("HTTP {code}: {text}"),
            }
        }
        other => anyhow::anyhow!("{other}"),
    }
}

impl Client {
    pub fn new(base: &str) -> Client {
        Client { base: base.trim_end_matches('/').to_string() }
    }

    fn get_json<T: serde::de::DeserializeOwned>(&self, path: &str) -> Result<T> {
        let response = ureq::get(&format!("{}{path}", self.base)).call().map_err(api_error)?;
        // Results can be large: read the whole body rather than `into_string`'s 10 MB.
        let mut text = String::new();
        std::io::Read::read_to_string(&mut response.into_reader(), &mut text)
            .with_context(|| format!("reading the answer to GET {path}"))?;
        codec::from_json(&text).with_context(|| format!("decoding the answer to GET {path}"))
    }

    pub fn submit(&self, submission: &Submission) -> Result<JobStatus> {
        let text = ureq::post(&format!("{}/v1/jobs", self.base))
            .set("content-type", "application/json")
            .send_string(&codec::to_json(submission))
            .map_err(api_error)?
            .into_string()?;
        Ok(codec::from_json(&text)?)
    }

    pub fn status(&self, id: &str) -> Result<JobStatus> {
        self.get_json(&format!("/v1/jobs/{id}"))
    }

    pub fn list(&self) -> Result<Vec<JobStatus>> {
        self.get_json("/v1/jobs")
    }

    pub fn cancel(&self, id: &str) -> Result<JobStatus> {
        let text = ureq::delete(&format!("{}/v1/jobs/{id}", self.base)).call().map_err(api_error)?.into_string()?;
        Ok(codec::from_json(&text)?)
    }

    pub fn result(&self, id: &str) -> Result<RunResult> {
        self.get_json(&format!("/v1/jobs/{id}/result"))
    }

    /// Stream the job's spike batches from `from_seq` until it ends, calling `on_batch` for each.
    pub fn follow(&self, id: &str, from_seq: u64, on_batch: &mut dyn FnMut(SpikeBatch) -> Result<()>) -> Result<()> {
        let response =
            ureq::get(&format!("{}/v1/jobs/{id}/spikes?from_seq={from_seq}", self.base)).call().map_err(api_error)?;
        let mut expected = from_seq;
        for line in BufReader::new(response.into_reader()).lines() {
            let line = line.context("reading the spike stream")?;
            if line.is_empty() {
                continue;
            }
            match codec::from_json::<StreamRecord>(&line)? {
                StreamRecord::Batch(batch) => {
                    if batch.seq != expected {
                        bail!("spike stream skipped from batch {expected} to {}", batch.seq);
                    }
                    expected += 1;
                    on_batch(batch)?;
                }
                other => bail!("unexpected record in the spike stream: {other:?}"),
            }
        }
        Ok(())
    }
}

#[derive(Clone, Copy, ValueEnum)]
pub enum TargetArg {
    Board,
    Sim,
    Any,
}

impl From<TargetArg> for Target {
    fn from(t: TargetArg) -> Target {
        match t {
            TargetArg::Board => Target::Board,
            TargetArg::Sim => Target::Sim,
            TargetArg::Any => Target::Any,
        }
    }
}

/// Which service to talk to.
#[derive(Args, Clone)]
pub struct ServiceArgs {
    /// Service URL (default: $S2_URL, else the gateway at http://127.0.0.1:8080, or the simulation
    /// service at http://127.0.0.1:8081 for `--target sim`).
    #[arg(long)]
    url: Option<String>,
}

impl ServiceArgs {
    fn client(&self, target: Option<Target>) -> Client {
        let default = match target {
            Some(Target::Sim) => "http://127.0.0.1:8081",
            _ => "http://127.0.0.1:8080",
        };
        let url = self.url.clone().or_else(|| std::env::var("S2_URL").ok()).unwrap_or_else(|| default.into());
        Client::new(&url)
    }
}

#[derive(Args)]
pub struct SubmitArgs {
    /// Job file (JSON), or `-` for standard input.
    job: PathBuf,
    #[arg(long, value_enum, default_value_t = TargetArg::Any)]
    target: TargetArg,
    #[arg(long, default_value = "")]
    owner: String,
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
pub struct IdArgs {
    id: String,
    #[command(flatten)]
    service: ServiceArgs,
}

#[derive(Args)]
pub struct SpikesArgs {
    id: String,
    /// Start at this batch sequence number (resume a stream).
    #[arg(long, default_value_t = 0)]
    from_seq: u64,
    #[command(flatten)]
    service: ServiceArgs,
}

#[derive(Args)]
pub struct ResultArgs {
    id: String,
    #[arg(long)]
    out: Option<PathBuf>,
    /// Draw a spike raster (SVG).
    #[arg(long)]
    plot: Option<PathBuf>,
    #[command(flatten)]
    service: ServiceArgs,
}

#[derive(Args)]
pub struct QueueArgs {
    #[command(flatten)]
    service: ServiceArgs,
}

fn describe(s: &JobStatus) -> String {
    let reason =
        s.reason.as_deref().map(|r| format!(" ({r}: {})", s.message.as_deref().unwrap_or(""))).unwrap_or_default();
    format!(
        "{}  {:<9} {:<5} {} steps, {} batches, attempt {}  {}{reason}",
        s.id,
        s.state.name(),
        s.target.name(),
        s.steps,
        s.batches,
        s.attempts,
        s.name
    )
}

pub fn submit(args: &SubmitArgs) -> Result<()> {
    let job = read_job(&args.job)?;
    let target: Target = args.target.into();
    let client = args.service.client(Some(target));
    let status = client.submit(&Submission { target, owner: args.owner.clone(), job })?;
    say!("{}", status.id);
    if !args.follow {
        return Ok(());
    }
    let steps = status.steps;
    let mut spikes = 0usize;
    client.follow(&status.id, 0, &mut |batch| {
        spikes += batch.spikes.len();
        eprint!("\r{} of {steps} steps, {spikes} spikes   ", batch.step_end);
        Ok(())
    })?;
    eprintln!();
    let end = client.status(&status.id)?;
    eprintln!("{}", describe(&end));
    if let Some(path) = &args.out {
        let result = client.result(&status.id)?;
        std::fs::write(path, codec::to_json(&result)).with_context(|| format!("writing {}", path.display()))?;
    }
    if end.state != s2_proto::service::JobState::Completed {
        bail!("job {} ended {}", end.id, end.state.name());
    }
    Ok(())
}

pub fn status(args: &IdArgs) -> Result<()> {
    let s = args.service.client(None).status(&args.id)?;
    say!("{}", describe(&s));
    for t in &s.history {
        say!("  {:<9} at {} ms", t.state.name(), t.at_ms);
    }
    Ok(())
}

pub fn cancel(args: &IdArgs) -> Result<()> {
    say!("{}", describe(&args.service.client(None).cancel(&args.id)?));
    Ok(())
}

pub fn queue(args: &QueueArgs) -> Result<()> {
    for s in args.service.client(None).list()? {
        say!("{}", describe(&s));
    }
    Ok(())
}

pub fn spikes(args: &SpikesArgs) -> Result<()> {
    args.service.client(None).follow(&args.id, args.from_seq, &mut |batch| {
        say!("{}", codec::to_json(&StreamRecord::Batch(batch)));
        Ok(())
    })
}

pub fn result(args: &ResultArgs) -> Result<()> {
    let result = args.service.client(None).result(&args.id)?;
    match &args.out {
        Some(path) => {
            std::fs::write(path, codec::to_json(&result)).with_context(|| format!("writing {}", path.display()))?
        }
        None => say!("{}", codec::to_json(&result)),
    }
    if let Some(path) = &args.plot {
        plot::write(path, &plot::raster(&result))?;
    }
    Ok(())
}
