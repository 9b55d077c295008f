//! `s2 live`: a live job from the command line. Inputs are read as JSON lines (from a file or
//! standard input) and sent as they come; spike batches and polar states go to standard output
//! as JSON lines, the job's counters to standard error each second.

use crate::client::{describe, ServiceArgs};
use crate::run::read_job;
use anyhow::{bail, Context, Result};
use clap::Args;
use s2_client::{JobService, LiveJob};
use s2_proto::live::{check, Applied, Live, LiveInput, SeqGenSpec};
use s2_proto::service::{JobState, Submission, Target};
use s2_proto::{codec, Job, Limits, StreamRecord};
use serde::Deserialize;
use std::io::{BufRead, Write};
use std::path::PathBuf;
use std::time::{Duration, Instant};

#[derive(Args)]
pub(crate) struct LiveArgs {
    /// Job file (JSON).
    job: PathBuf,
    /// Where it runs: `sim` or `any` (live jobs run on the CPU twin).
    #[arg(long, default_value = "sim")]
    target: Target,
    /// Tick period in microseconds (1000: SpiNNaker2's); 0 runs free (the CPU twin only).
    #[arg(long, default_value_t = 1000)]
    tick_us: u32,
    /// The job ends with `lease_expired` once this command has been gone this long.
    #[arg(long, default_value_t = 3000)]
    lease_ms: u32,
    /// The sequence generator's design (JSON, from `s2 seqgen design --spec`), for `seq_gen`
    /// control inputs.
    #[arg(long)]
    seqgen: Option<PathBuf>,
    /// Inputs, one JSON object per line, `{"step": 500, "input": {"inject": {"population":
    /// "kick", "neurons": [3]}}}` (without `step`: as soon as it can land), sent as each line
    /// arrives; `-` reads standard input.
    #[arg(long)]
    inputs: Option<PathBuf>,
    /// Write the result here at the end (JSON).
    #[arg(long)]
    out: Option<PathBuf>,
    #[command(flatten)]
    service: ServiceArgs,
}

/// One line of `--inputs`.
#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct InputLine {
    #[serde(default)]
    step: Option<u32>,
    input: LiveInput,
}

/// A line of `--inputs` as (step, input), checked against the job where it can be without the
/// service's tuning curves, so that a mistake is named here with its field.
fn parse_line(job: &Job, line: &str) -> Result<(Option<u32>, LiveInput)> {
    let InputLine { step, input } = serde_json::from_str(line)?;
    if let Some(input) = input.clone().into_engine_input(step.unwrap_or(0)) {
        let applied = Applied { step: step.unwrap_or(0), input };
        check(&job.network, &applied, &Limits::default()).map_err(|errors| anyhow::anyhow!("{errors}"))?;
    }
    Ok((step, input))
}

/// The lines of `--inputs`, numbered from 1, from a thread: a quiet standard input never holds
/// up the job's output.
fn read_inputs(path: &PathBuf) -> Result<std::sync::mpsc::Receiver<(usize, std::io::Result<String>)>> {
    let reader: Box<dyn BufRead + Send> = if path.as_os_str() == "-" {
        Box::new(std::io::BufReader::new(std::io::stdin()))
    } else {
        let file = std::fs::File::open(path).with_context(|| format!("opening {}", path.display()))?;
        Box::new(std::io::BufReader::new(file))
    };
    let (lines, received) = std::sync::mpsc::channel();
    std::thread::spawn(move || {
        for (n, line) in reader.lines().enumerate() {
            if lines.send((n + 1, line)).is_err() {
                break;
            }
        }
    });
    Ok(received)
}

/// Write the batches and polar states `run` has received as JSON lines, waiting at most `wait`
/// for the first batch; whether any batch came.
fn forward(run: &LiveJob, wait: Duration, out: &mut impl Write) -> Result<bool> {
    let mut print = |line: String| match writeln!(out, "{line}") {
        // A reader that went away (`| head`) ends the command quietly.
        Err(e) if e.kind() == std::io::ErrorKind::BrokenPipe => std::process::exit(0),
        other => other.context("writing to standard output"),
    };
    let mut came = false;
    while let Some(batch) = run.next_batch(if came { Duration::ZERO } else { wait })? {
        came = true;
        print(codec::to_json(&StreamRecord::Batch(batch)))?;
    }
    while let Some(state) = run.next_polar(Duration::ZERO)? {
        print(serde_json::json!({ "polar": state }).to_string())?;
    }
    Ok(came)
}

pub(crate) fn live(args: &LiveArgs) -> Result<()> {
    let job = read_job(&args.job)?;
    let seqgen: Option<SeqGenSpec> = match &args.seqgen {
        Some(path) => {
            let text = std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
            Some(serde_json::from_str(&text).with_context(|| format!("parsing {}", path.display()))?)
        }
        None => None,
    };
    let target = args.target;
    args.service.zenoh_stream("s2 live", args.out.is_some())?;
    let client = args.service.zenoh_client(Some(target))?;
    let live = Live { tick_us: (args.tick_us > 0).then_some(args.tick_us), lease_ms: args.lease_ms, seqgen };
    let submission = Submission { live: Some(live), ..Submission::new(target, job.clone()) };
    let mut run = client.start_live(&submission)?;
    eprintln!(
        "live job {} submitted; it ends when its steps are done, or with lease_expired once this command is gone",
        run.id
    );
    let inputs = args.inputs.as_ref().map(read_inputs).transpose()?;
    let (mut refused, mut told) = (0usize, Instant::now());
    let mut out = std::io::stdout().lock();
    let end = loop {
        // Inputs first: one for the next step must not wait behind the output.
        for (n, line) in inputs.iter().flat_map(|lines| lines.try_iter()) {
            let line = line.with_context(|| format!("reading inputs line {n}"))?;
            if line.trim().is_empty() {
                continue;
            }
            match parse_line(&job, &line) {
                Ok((step, input)) => {
                    run.send(step, input)?;
                }
                Err(error) => {
                    eprintln!("inputs line {n} not sent: {error:#}");
                    refused += 1;
                }
            }
        }
        let quiet = !forward(&run, Duration::from_millis(20), &mut out)?;
        if quiet || told.elapsed() > Duration::from_secs(1) {
            let status = run.status()?;
            if told.elapsed() > Duration::from_secs(1) {
                told = Instant::now();
                eprintln!("{}", describe(&status));
            }
            if status.state.is_terminal() {
                break status;
            }
        }
    };
    // What was published before the end and has not been read yet.
    while forward(&run, Duration::from_millis(200), &mut out)? {}
    eprintln!("{}", describe(&end));
    if let (Some(path), JobState::Completed) = (&args.out, end.state) {
        // Results come over HTTP (`--url`).
        let result = args.service.http_client(Some(target))?.result(&end.id)?;
        std::fs::write(path, codec::to_json(&result)).with_context(|| format!("writing {}", path.display()))?;
    }
    if end.state != JobState::Completed {
        bail!("job {} ended {}", end.id, end.state.name());
    }
    if refused > 0 {
        bail!("{refused} input line(s) not sent (see above)");
    }
    Ok(())
}
