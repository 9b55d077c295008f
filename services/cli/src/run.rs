//! `s2 run` and `s2 validate`.

use crate::plot;
use anyhow::{Context, Result};
use clap::{Args, ValueEnum};
use indicatif::{ProgressBar, ProgressStyle};
use s2_engine::{EngineKind, Observer};
use s2_proto::service::Target;
use s2_proto::{codec, Job, Limits, RunResult, ValidJob};
use std::io::{IsTerminal, Read, Write};
use std::path::{Path, PathBuf};
use std::process::ExitCode;

#[derive(Args)]
pub(crate) struct RunArgs {
    /// Job file (JSON), or `-` for standard input.
    pub job: PathBuf,
    /// Run this many steps instead of the job's `run.steps`.
    #[arg(long)]
    pub steps: Option<u32>,
    #[command(flatten)]
    pub output: OutputArgs,
    /// Which CPU engine to use.
    #[arg(long, value_enum, default_value_t = EngineChoice::Fast)]
    engine: EngineChoice,
}

/// Where and how to write a run's results.
#[derive(Args)]
pub(crate) struct OutputArgs {
    /// Write the results here (format from --format).
    #[arg(long)]
    out: Option<PathBuf>,
    /// Format of --out: one JSON document, or newline-delimited records.
    #[arg(long, value_enum, default_value_t = Format::Json)]
    format: Format,
    /// Draw a spike raster (SVG).
    #[arg(long)]
    plot: Option<PathBuf>,
    /// Draw the recorded membrane voltages (SVG; the job's `record.voltages`).
    #[arg(long)]
    plot_voltages: Option<PathBuf>,
    /// Print the run summary as one JSON line on stdout.
    #[arg(long)]
    summary_json: bool,
}

impl OutputArgs {
    /// Write the result where asked, and the summary to stdout (JSON) or stderr (text).
    pub(crate) fn emit(&self, result: &RunResult) -> Result<()> {
        if let Some(path) = &self.out {
            write_result(result, path, self.format)?;
        }
        if let Some(path) = &self.plot {
            plot::write(path, &plot::raster(result))?;
        }
        if let Some(path) = &self.plot_voltages {
            plot::write(path, &plot::voltages(result))?;
        }
        if self.summary_json {
            say!("{}", codec::to_json(&result.summary));
        } else {
            eprintln!("{}", describe(result));
        }
        Ok(())
    }
}

#[derive(Args)]
pub(crate) struct ValidateArgs {
    /// Job file (JSON), or `-` for standard input.
    job: PathBuf,
    /// Also map it for the board and predict its PEs' time per tick: `board`; `sim` checks the
    /// job alone.
    #[arg(long, default_value = "sim")]
    target: Target,
    /// The board to map for, with `--target board`.
    #[arg(long, value_enum, default_value = "1")]
    chips: s2_board::board::BoardKind,
    /// The tick the prediction is held against, in µs (1000: the chip runtime's default).
    #[arg(long, default_value_t = 1000)]
    tick_us: u32,
}

#[derive(Clone, Copy, ValueEnum)]
enum Format {
    Json,
    Ndjson,
}

#[derive(Clone, Copy, ValueEnum)]
enum EngineChoice {
    Fast,
    Reference,
}

/// Read a job file or standard input.
pub(crate) fn read_job(path: &Path) -> Result<Job> {
    let text = if path.as_os_str() == "-" {
        let mut text = String::new();
        std::io::stdin().read_to_string(&mut text).context("reading the job from standard input")?;
        text
    } else {
        std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?
    };
    codec::job_from_json(&text).with_context(|| format!("parsing {}", path.display()))
}

/// Read a result written by `s2 run --out` (JSON).
/// A run result written by `s2 run --out`, in either format: one JSON document, or NDJSON records.
pub(crate) fn read_result(path: &Path) -> Result<RunResult> {
    let text = std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
    let context = || format!("parsing {} as a run result (s2 run --out, --format json or ndjson)", path.display());
    let mut lines = text.lines().filter(|line| !line.trim().is_empty());
    let first = lines.next().unwrap_or("");
    match codec::from_json::<s2_proto::StreamRecord>(first) {
        // A header line: the NDJSON records of `--format ndjson`.
        Ok(header @ s2_proto::StreamRecord::Header { .. }) => {
            let records = std::iter::once(Ok(header)).chain(lines.map(codec::from_json::<s2_proto::StreamRecord>));
            let records: Vec<_> = records.collect::<Result<_, _>>().with_context(context)?;
            RunResult::from_records(records).with_context(context)
        }
        _ => codec::from_json(&text).with_context(context),
    }
}

/// Shows progress on stderr when it is a terminal.
struct Progress(Option<ProgressBar>);

impl Progress {
    fn new(steps: u32) -> Progress {
        let visible = std::io::stderr().is_terminal() && steps >= 10_000;
        Progress(visible.then(|| {
            let bar = ProgressBar::new(steps as u64);
            bar.set_style(
                ProgressStyle::with_template("{bar:40} {pos}/{len} steps  {per_sec}  eta {eta}")
                    .expect("static template"),
            );
            bar
        }))
    }
}

impl Observer for Progress {
    fn on_progress(&mut self, done: u32, _total: u32) {
        if let Some(bar) = &self.0 {
            bar.set_position(done as u64);
        }
    }
}

/// `job`, validated, or every problem with its field path.
pub(crate) fn valid(job: s2_proto::Job) -> Result<s2_proto::ValidJob> {
    s2_proto::validate_owned(job, &Limits::default()).map_err(|errors| anyhow::anyhow!("invalid job:\n{errors}"))
}

/// The last step before which some stimulus generator of `job` stops, if one stops at all.
fn stimulus_end(job: &s2_proto::Job) -> Option<u32> {
    use s2_proto::Generator;
    let ends = job.stimulus.iter().flat_map(|s| &s.generators).filter_map(|generator| match generator {
        Generator::Periodic(p) => p.stop,
        Generator::Poisson(p) => p.stop,
        Generator::PoissonRefractory(r) => r.stop,
        Generator::Schedule(segments) => segments.iter().map(|s| s.to).max(),
        Generator::Times(_) => None,
    });
    ends.max()
}

pub(crate) fn run(args: RunArgs) -> Result<()> {
    let mut job = read_job(&args.job)?;
    if let Some(steps) = args.steps {
        // Drives written for the job's own length stop there: the run goes on without them.
        if let Some(end) = stimulus_end(&job).filter(|&end| steps > job.run.steps && end <= job.run.steps) {
            eprintln!(
                "warning: --steps {steps} runs past the job's {} steps, but its stimulus ends at step {end} \
                 (a designed job's drives end with the length it was designed for: redesign it with \
                 `s2 seqgen design --steps {steps}` to keep them going)",
                job.run.steps
            );
        }
        job.run.steps = steps;
    }
    let kind = match args.engine {
        EngineChoice::Fast => EngineKind::Fast,
        EngineChoice::Reference => EngineKind::Reference,
    };
    let job = valid(job)?;
    let mut engine = s2_engine::build(kind, &job);
    let mut progress = Progress::new(job.run.steps);
    let result = s2_engine::run_with(engine.as_mut(), &job, job.run.steps, &mut progress);
    if let Some(bar) = progress.0 {
        bar.finish_and_clear();
    }
    args.output.emit(&result)
}

fn write_result(result: &RunResult, path: &Path, format: Format) -> Result<()> {
    let file = std::fs::File::create(path).with_context(|| format!("creating {}", path.display()))?;
    let mut out = std::io::BufWriter::new(file);
    match format {
        Format::Json => serde_json::to_writer(&mut out, result)?,
        Format::Ndjson => result.write_ndjson(&mut out)?,
    }
    out.flush().with_context(|| format!("writing {}", path.display()))
}

fn describe(result: &RunResult) -> String {
    let s = &result.summary;
    let counts: Vec<String> = s.spike_counts.iter().map(|c| format!("{} {}", c.population, c.spikes)).collect();
    format!(
        "{} steps on the {} engine in {:.3} ms ({:.3} µs/step); spikes: {}",
        s.steps,
        s.engine,
        s.engine_wall_s * 1e3,
        s.us_per_step,
        counts.join(", ")
    )
}

pub(crate) fn validate(args: ValidateArgs) -> Result<ExitCode> {
    let job = read_job(&args.job)?;
    match s2_proto::validate(&job, &Limits::default()) {
        Ok(valid) => {
            let neurons: u64 = job.network.populations.iter().map(|p| p.size as u64).sum();
            say!(
                "{}: valid ({} populations, {} neurons, {} projections, {} steps)",
                args.job.display(),
                job.network.populations.len(),
                neurons,
                job.network.projections.len(),
                job.run.steps
            );
            if args.target == Target::Board {
                return predict_board(&args, &valid);
            }
            Ok(ExitCode::SUCCESS)
        }
        Err(errors) => {
            say!("{errors}");
            eprintln!("{}: {} problem(s)", args.job.display(), errors.count());
            Ok(ExitCode::from(2))
        }
    }
}

/// Map `job` for the board and say what its slowest PE's own work takes of a tick; a job that
/// does not map fails (exit 2), one whose work takes more than `budget::WARN_SHARE` is warned of.
fn predict_board(args: &ValidateArgs, job: &ValidJob) -> Result<ExitCode> {
    use s2_board::budget::{OwnWork, PeClock, WARN_SHARE};
    let options = s2_board::mapper::MapOptions { board: args.chips, ..Default::default() };
    let mapping = match s2_board::mapper::map(job, &options) {
        Ok(mapping) => mapping,
        Err(error) => {
            say!("board: does not map onto a board of {}: {error}", args.chips.describe());
            return Ok(ExitCode::from(2));
        }
    };
    let Some(slowest) = OwnWork::slowest(&mapping.images) else { return Ok(ExitCode::SUCCESS) };
    let (clock, tick_us) = (PeClock::default(), f64::from(args.tick_us));
    say!(
        "board: {} PEs on {}; the slowest PE's own work, {}, is {} instructions per tick, {:.1} µs at {} MHz and {} cycles per instruction: {:.0} % of a {tick_us} µs tick, before the spikes it receives",
        mapping.images.len(),
        args.chips.describe(),
        mapping.describe_pe(job, slowest.image),
        slowest.instructions,
        slowest.us,
        clock.mhz,
        clock.cycles_per_instruction,
        100.0 * slowest.us / tick_us
    );
    if slowest.warns(tick_us) {
        say!(
            "warning: the board may not keep a {tick_us} µs tick: one PE's own work takes more than {:.0} % of it, and the spikes it receives come on top",
            100.0 * WARN_SHARE
        );
    }
    Ok(ExitCode::SUCCESS)
}
