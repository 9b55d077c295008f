//! `s2gate._native`: the Python package's bridge to the workspace's own crates. Jobs go in as
//! JSON text (what the Python side serialises, the same bytes the CLI reads); results come out
//! as a `NativeResult` whose spikes and voltages cross as raw little-endian arrays, so numpy
//! takes them without a copy per spike. The arithmetic is the engines' own: a run here is the
//! run of `s2 run`, bit for bit. Errors raise the classes of `s2gate.errors`, with the field's
//! path where one is known.

use pyo3::prelude::*;
use pyo3::types::PyBytes;
use s2_engine::seqgen::{self, SeqGenParams, SeqGenRequest, Shape};
use s2_engine::{EngineKind, Observer};
use s2_proto::codec::{self, CodecError};
use s2_proto::{Limits, PerNeuron, RunResult, SpecErrors, StreamRecord};
use std::time::{Duration, Instant};

pyo3::import_exception!(s2gate.errors, InvalidJob);
pyo3::import_exception!(s2gate.errors, SeqGenError);

/// `InvalidJob(message, field, problems)`: `problems` lists every `(field, message)` found.
fn invalid_job(message: String, problems: Vec<(String, String)>) -> PyErr {
    let field = problems.first().map(|(field, _)| field.clone());
    InvalidJob::new_err((message, field, problems))
}

fn undecodable_job(error: CodecError) -> PyErr {
    let field = error.path().map(String::from);
    let problems = field.iter().map(|f| (f.clone(), error.to_string())).collect();
    invalid_job(error.to_string(), problems)
}

fn spec_errors(errors: SpecErrors) -> PyErr {
    let problems = errors.errors.iter().map(|e| (e.path.clone(), e.problem.to_string())).collect();
    invalid_job(format!("invalid job:\n{errors}"), problems)
}

fn seqgen_error(error: seqgen::SeqGenError) -> PyErr {
    let field = match &error {
        seqgen::SeqGenError::Parameter { field, .. } => Some(field.to_string()),
        _ => None,
    };
    SeqGenError::new_err((error.to_string(), field))
}

fn parameter_error(field: &str, message: impl std::fmt::Display) -> PyErr {
    SeqGenError::new_err((format!("{field}: {message}"), Some(field.to_string())))
}

/// A job from its JSON text, validated against the CLI's limits.
fn valid_job(job_json: &str) -> PyResult<s2_proto::ValidJob> {
    let job = codec::job_from_json(job_json).map_err(undecodable_job)?;
    s2_proto::validate_owned(job, &Limits::default()).map_err(spec_errors)
}

/// Check a job (its JSON text) as `s2 validate` does; raises `InvalidJob` naming every field.
#[pyfunction]
fn validate(job_json: &str) -> PyResult<()> {
    valid_job(job_json).map(drop)
}

/// The values of an injected current (a job's `currents[k].source`, JSON) for neuron `neuron` at
/// steps `0..steps`, by MODEL.md §6b: what the engines add to its bias.
#[pyfunction]
fn current_values(source_json: &str, neuron: u32, steps: u32) -> PyResult<Vec<f32>> {
    let source: s2_proto::CurrentSource =
        codec::from_json(source_json).map_err(|e| pyo3::exceptions::PyValueError::new_err(e.to_string()))?;
    if matches!(&source, s2_proto::CurrentSource::Noise(n) if n.interval == 0) {
        return Err(pyo3::exceptions::PyValueError::new_err("noise.interval: must be at least 1"));
    }
    if steps > Limits::default().max_steps.saturating_add(1) {
        return Err(pyo3::exceptions::PyValueError::new_err(format!("{steps} steps: over the limit")));
    }
    Ok((0..steps).map(|t| s2_proto::model::current_value(&source, neuron, t)).collect())
}

/// A run's result, kept in Rust; Python reads it as arrays and JSON.
#[pyclass(frozen, module = "s2gate._native")]
struct NativeResult(RunResult);

#[pymethods]
impl NativeResult {
    /// Everything but the spikes and voltage values, as JSON: format, job_name, populations,
    /// sizes, summary, batches as `[seq, step_start, step_end, spikes]` and voltage traces as
    /// `[population, neuron, samples]`.
    fn meta_json(&self) -> String {
        let r = &self.0;
        let batches: Vec<(u64, u32, u32, usize)> =
            r.batches.iter().map(|b| (b.seq, b.step_start, b.step_end, b.spikes.len())).collect();
        let traces: Vec<(&str, u32, usize)> =
            r.voltages.iter().map(|v| (v.population.as_str(), v.neuron, v.values.len())).collect();
        serde_json::json!({
            "format": r.format,
            "job_name": r.job_name,
            "populations": r.populations,
            "sizes": r.sizes,
            "summary": r.summary,
            "batches": batches,
            "voltages": traces,
        })
        .to_string()
    }

    /// Every spike as little-endian `u32` triples (step, population, neuron), in the result's
    /// order: by batch, then step, population and neuron.
    fn spikes(&self, py: Python<'_>) -> PyResult<Py<PyBytes>> {
        let count = self.0.batches.iter().map(|b| b.spikes.len()).sum();
        spike_bytes(py, count, self.0.spikes())
    }

    /// Voltage trace `index` (in `meta_json`'s order) as little-endian `f32`s, bit for bit.
    fn voltage<'py>(&self, py: Python<'py>, index: usize) -> PyResult<Bound<'py, PyBytes>> {
        let trace = self
            .0
            .voltages
            .get(index)
            .ok_or_else(|| pyo3::exceptions::PyIndexError::new_err(format!("no voltage trace {index}")))?;
        PyBytes::new_with(py, trace.values.len() * 4, |buffer| {
            for (chunk, value) in buffer.chunks_exact_mut(4).zip(&trace.values) {
                chunk.copy_from_slice(&value.to_le_bytes());
            }
            Ok(())
        })
    }

    /// The result as `s2 run --out` writes it (one JSON document).
    fn to_json(&self) -> String {
        codec::to_json(&self.0)
    }

    /// A result from `s2 run --out` text (one JSON document, or NDJSON records) or from a
    /// service's `/v1/jobs/ID/result`.
    #[staticmethod]
    fn from_json(text: &str) -> PyResult<NativeResult> {
        let bad = |e: &dyn std::fmt::Display| pyo3::exceptions::PyValueError::new_err(format!("not a run result: {e}"));
        let mut lines = text.lines().filter(|line| !line.trim().is_empty());
        match codec::from_json::<StreamRecord>(lines.next().unwrap_or("")) {
            Ok(header @ StreamRecord::Header { .. }) => {
                let records = std::iter::once(Ok(header)).chain(lines.map(codec::from_json::<StreamRecord>));
                let records: Vec<StreamRecord> = records.collect::<Result<_, _>>().map_err(|e| bad(&e))?;
                RunResult::from_records(records).map(NativeResult).map_err(|e| bad(&e))
            }
            _ => codec::from_json(text).map(NativeResult).map_err(|e| bad(&e)),
        }
    }
}

/// Little-endian `u32` triples (step, population, neuron) of the `count` spikes of `spikes`.
fn spike_bytes<'a>(
    py: Python<'_>,
    count: usize,
    spikes: impl Iterator<Item = &'a s2_proto::SpikeEvent>,
) -> PyResult<Py<PyBytes>> {
    let bytes = PyBytes::new_with(py, count * 12, |buffer| {
        for (chunk, spike) in buffer.chunks_exact_mut(12).zip(spikes) {
            chunk[0..4].copy_from_slice(&spike.step.to_le_bytes());
            chunk[4..8].copy_from_slice(&spike.population.to_le_bytes());
            chunk[8..12].copy_from_slice(&spike.neuron.to_le_bytes());
        }
        Ok(())
    })?;
    Ok(bytes.unbind())
}

/// One spike batch from its JSON (a zenoh publication, a `batches` reply, or an NDJSON stream
/// line of type `batch`): `(seq, step_start, step_end, spikes)`, the spikes as in
/// `NativeResult::spikes`.
#[pyfunction]
fn batch_from_json(py: Python<'_>, text: &[u8]) -> PyResult<(u64, u32, u32, Py<PyBytes>)> {
    let batch: s2_proto::SpikeBatch = codec::from_json_bytes(text)
        .map_err(|e| pyo3::exceptions::PyValueError::new_err(format!("not a spike batch: {e}")))?;
    Ok((batch.seq, batch.step_start, batch.step_end, spike_bytes(py, batch.spikes.len(), batch.spikes.iter())?))
}

/// Tells Python of a run's progress at most every 100 ms, and ends the run at Ctrl-C (or any
/// exception its callback raises), which it keeps to raise once the engine has stopped.
struct PythonObserver {
    callback: Option<Py<PyAny>>,
    last: Instant,
    raised: Option<PyErr>,
}

impl PythonObserver {
    const EVERY: Duration = Duration::from_millis(100);
}

impl Observer for PythonObserver {
    fn on_progress(&mut self, done: u32, total: u32) {
        if self.raised.is_some() || (done < total && self.last.elapsed() < Self::EVERY) {
            return;
        }
        self.last = Instant::now();
        self.raised = Python::attach(|py| {
            py.check_signals().err().or_else(|| self.callback.as_ref()?.call1(py, (done, total)).err())
        });
    }

    fn keep_going(&mut self) -> bool {
        self.raised.is_none()
    }
}

/// Run a job (its JSON text) on a CPU engine, as `s2 run` does: `steps` instead of the job's
/// own, `engine` `fast` (default) or `reference`; `progress(done, total)` is called as it goes.
/// The GIL is released while the engine runs.
#[pyfunction]
#[pyo3(signature = (job_json, steps=None, engine="fast", progress=None))]
fn run(
    py: Python<'_>,
    job_json: &str,
    steps: Option<u32>,
    engine: &str,
    progress: Option<Py<PyAny>>,
) -> PyResult<NativeResult> {
    let kind = engine_kind(engine)?;
    let mut job = codec::job_from_json(job_json).map_err(undecodable_job)?;
    if let Some(steps) = steps {
        job.run.steps = steps;
    }
    let job = s2_proto::validate_owned(job, &Limits::default()).map_err(spec_errors)?;
    let mut observer = PythonObserver { callback: progress, last: Instant::now(), raised: None };
    let result = py.detach(|| {
        let mut engine = s2_engine::build(kind, &job);
        s2_engine::run_with(engine.as_mut(), &job, job.run.steps, &mut observer)
    });
    match observer.raised {
        Some(error) => Err(error),
        None => Ok(NativeResult(result)),
    }
}

/// The engine a name means: `fast` or `reference`.
fn engine_kind(name: &str) -> PyResult<EngineKind> {
    match name {
        "fast" => Ok(EngineKind::Fast),
        "reference" => Ok(EngineKind::Reference),
        other => Err(pyo3::exceptions::PyValueError::new_err(format!(
            "engine {other:?}: expected \"fast\" or \"reference\""
        ))),
    }
}

/// A simulation that goes on: a job's engine, kept between calls of `advance`, each of which
/// runs the next steps from the state the last one left and gives their result (its steps
/// numbered from the call's first, 0). What `s2gate.pynn`'s `run()` twice needs.
#[pyclass(frozen, module = "s2gate._native")]
struct Simulation(std::sync::Mutex<Running>);

struct Running {
    job: s2_proto::ValidJob,
    engine: Box<dyn s2_engine::Engine>,
    done: u32,
}

#[pymethods]
impl Simulation {
    /// A simulation of a job (its JSON text, validated as `run` validates it; its own step count
    /// is not read) on the `engine` `fast` or `reference`, at step 0.
    #[new]
    #[pyo3(signature = (job_json, engine="fast"))]
    fn new(job_json: &str, engine: &str) -> PyResult<Simulation> {
        let kind = engine_kind(engine)?;
        let job = valid_job(job_json)?;
        let engine = s2_engine::build(kind, &job);
        Ok(Simulation(std::sync::Mutex::new(Running { job, engine, done: 0 })))
    }

    /// Run the next `steps` steps (the GIL released) and give their result.
    fn advance(&self, py: Python<'_>, steps: u32) -> PyResult<NativeResult> {
        let mut running = self.running()?;
        let end = running.done.checked_add(steps).filter(|&end| end < u32::MAX).ok_or_else(|| {
            pyo3::exceptions::PyValueError::new_err(format!("{steps} more steps would pass 2^32 - 1 in all"))
        })?;
        let Running { job, engine, .. } = &mut *running;
        let result = py.detach(|| s2_engine::run_with(engine.as_mut(), job, steps, &mut ()));
        running.done = end;
        Ok(NativeResult(result))
    }

    /// Steps run so far.
    #[getter]
    fn steps_done(&self) -> PyResult<u32> {
        Ok(self.running()?.done)
    }
}

impl Simulation {
    fn running(&self) -> PyResult<std::sync::MutexGuard<'_, Running>> {
        self.0.lock().map_err(|_| pyo3::exceptions::PyRuntimeError::new_err("the simulation's last run panicked"))
    }
}

/// The parameters of a request (its JSON: `s2 seqgen`'s parameters, as keyword arguments), with
/// a wanted `dwell` turned into rotation ISIs.
fn params(request_json: &str) -> PyResult<SeqGenParams> {
    let request: SeqGenRequest = codec::from_json(request_json)
        .map_err(|e| SeqGenError::new_err((e.to_string(), e.path().map(String::from))))?;
    request.params().map_err(seqgen_error)
}

/// A design as the Python side reads it: `job`, `spec` (what a live job's `seqgen` needs),
/// `tuning` (the values the rules derived) and `speed_isi` (the rotation drive, from `dwell` where
/// one was wanted). Serialised by the codec, so that f32 values are written as the CLI writes
/// them (shortest round-trip form).
#[derive(serde::Serialize)]
struct DesignOut {
    job: s2_proto::Job,
    spec: s2_proto::live::SeqGenSpec,
    tuning: seqgen::Tuning,
    speed_isi: PerNeuron<f64>,
}

fn design_out(params: &SeqGenParams) -> PyResult<DesignOut> {
    let design = seqgen::design(params).map_err(seqgen_error)?;
    Ok(DesignOut {
        job: design.job,
        spec: params.design.clone(),
        tuning: design.tuning,
        speed_isi: params.control.speed_isi.clone(),
    })
}

/// Design the paper's sequence generator (`s2 seqgen design`); `request_json` holds its
/// keyword arguments.
#[pyfunction]
fn seqgen_design(py: Python<'_>, request_json: &str) -> PyResult<String> {
    py.detach(|| Ok(codec::to_json(&design_out(&params(request_json)?)?)))
}

/// The tuning curves (`s2 seqgen tune`): `{"curve": [...], "shape": {...} or null}`.
#[pyfunction]
fn seqgen_tune(py: Python<'_>, request_json: &str) -> PyResult<String> {
    py.detach(|| {
        let curve = seqgen::tuning_curves(&params(request_json)?).map_err(seqgen_error)?;
        Ok(serde_json::json!({ "curve": curve, "shape": seqgen::dwell_shape(&curve) }).to_string())
    })
}

/// Fit per-node readout ISIs to a shape (`s2 seqgen fit`): `shape` is `circle`, `rose:P`,
/// `harmonic:K,A`, or `radii` one per node. Returns `{"fit": {...}, "design": {...}}`, the design
/// with the fitted readout ISIs.
#[pyfunction]
#[pyo3(signature = (request_json, shape=None, radii=None))]
fn seqgen_fit(py: Python<'_>, request_json: &str, shape: Option<String>, radii: Option<Vec<f64>>) -> PyResult<String> {
    py.detach(|| {
        let params = params(request_json)?;
        let shape = match (shape, radii) {
            (Some(text), None) => Shape::parse(&text).map_err(|e| parameter_error("shape", e))?,
            (None, Some(radii)) => Shape::PerNode(radii),
            _ => return Err(parameter_error("shape", "give a shape or radii, one of them")),
        };
        let targets = shape.targets(params.design.nodes).map_err(|e| parameter_error("shape", e))?;
        let started = Instant::now();
        let fit = seqgen::fit(&params, &targets).map_err(seqgen_error)?;
        let fit_ms = started.elapsed().as_secs_f64() * 1e3;
        let fitted = fit.apply(&params);
        #[derive(serde::Serialize)]
        struct FitOut {
            fit: seqgen::Fit,
            fit_ms: f64,
            design: DesignOut,
        }
        Ok(codec::to_json(&FitOut { design: design_out(&fitted)?, fit, fit_ms }))
    })
}

/// Decode a sequence generator's run into its polar trajectory (`s2 seqgen decode`); `nodes`
/// defaults to the size of the result's `wta` population.
#[pyfunction]
#[pyo3(signature = (result, nodes=None))]
fn seqgen_decode(result: &NativeResult, nodes: Option<u32>) -> PyResult<String> {
    let result = &result.0;
    let Some(nodes) = nodes.or_else(|| seqgen::wta_nodes(result)) else {
        return Err(parameter_error("nodes", "the result has no wta population; is it a sequence-generator run?"));
    };
    let trajectory = seqgen::decode(result, nodes, None).map_err(|e| parameter_error("result", e))?;
    Ok(codec::to_json(&trajectory))
}

/// The module.
#[pymodule(name = "_native")]
fn native(module: &Bound<'_, PyModule>) -> PyResult<()> {
    module.add_function(wrap_pyfunction!(validate, module)?)?;
    module.add_function(wrap_pyfunction!(run, module)?)?;
    module.add_function(wrap_pyfunction!(batch_from_json, module)?)?;
    module.add_function(wrap_pyfunction!(current_values, module)?)?;
    module.add_function(wrap_pyfunction!(seqgen_design, module)?)?;
    module.add_function(wrap_pyfunction!(seqgen_tune, module)?)?;
    module.add_function(wrap_pyfunction!(seqgen_fit, module)?)?;
    module.add_function(wrap_pyfunction!(seqgen_decode, module)?)?;
    module.add_class::<NativeResult>()?;
    module.add_class::<Simulation>()?;
    module.add("FORMAT_VERSION", s2_proto::FORMAT_VERSION)?;
    module.add("__version__", env!("CARGO_PKG_VERSION"))?;
    Ok(())
}
