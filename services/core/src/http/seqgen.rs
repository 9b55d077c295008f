//! The sequence generator over HTTP: design one (and fit its readout to a shape) as a job to
//! submit, and decode a completed one's spikes into its polar trajectory.

use super::line::Line;
use super::{blocking, error, read_body, refusal, Caller, JobId};
use crate::service::Service;
use axum::body::Body;
use axum::extract::State;
use axum::http::StatusCode;
use axum::response::{IntoResponse, Response};
use axum::{Extension, Json};
use s2_engine::seqgen::{self, SeqGenError, SeqGenRequest, Shape};
use s2_proto::live::SeqGenSpec;
use s2_proto::service::{ApiError, ErrorCode};
use s2_proto::Job;
use serde::{Deserialize, Serialize};
use std::sync::Arc;

/// Largest design request body.
const MAX_DESIGN_BODY: usize = 1 << 20;

/// Most WTA nodes of a design made here: those a live job may steer by its design.
const MAX_DESIGN_NODES: u32 = crate::service::MAX_LIVE_SEQGEN_NODES;

/// Neuron-updates a design may cost the service (its tuning-curve and fit batches, which use
/// every core): a few seconds of the machine.
const DESIGN_BUDGET: u64 = 600_000_000;

/// A sequence generator to design.
#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct DesignRequest {
    /// The design and its control, as `s2 seqgen` and the Python package take them.
    seqgen: SeqGenRequest,
    /// A target shape for the readout (`circle`, `rose:PETALS`, `harmonic:K,A`): per-node
    /// readout ISIs are fitted to it by one batch of 45 copies.
    #[serde(default)]
    shape: Option<String>,
}

/// The request's shape for the document (`SeqGenRequest`'s many fields are `s2 seqgen`'s, each
/// refused by name when out of range).
impl utoipa::PartialSchema for DesignRequest {
    fn schema() -> utoipa::openapi::RefOr<utoipa::openapi::schema::Schema> {
        use utoipa::openapi::schema::{AdditionalProperties, ObjectBuilder, Type};
        let seqgen = ObjectBuilder::new()
            .schema_type(Type::Object)
            .description(Some("The design: `nodes`, `t_isi`, `steps`, drive ISIs or wanted dwells, …"));
        let shape = ObjectBuilder::new()
            .schema_type(utoipa::openapi::schema::SchemaType::from_iter([Type::String, Type::Null]))
            .description(Some("A target shape: `circle`, `rose:PETALS` or `harmonic:K,A`"));
        ObjectBuilder::new()
            .property("seqgen", seqgen)
            .property("shape", shape)
            .required("seqgen")
            .additional_properties(Some(AdditionalProperties::FreeForm(false)))
            .into()
    }
}

impl utoipa::ToSchema for DesignRequest {}

/// A designed sequence generator.
#[derive(Serialize, utoipa::ToSchema)]
struct Designed {
    /// The job to submit.
    job: Job,
    /// The design's free parameters: what `live.seqgen` names to steer the job live.
    seqgen: SeqGenSpec,
    /// With a shape: the target radius per node (largest 1).
    targets: Option<Vec<f64>>,
    /// With a shape: the radius the fitted readout ISI gives each node.
    achieved: Option<Vec<f64>>,
    /// With a shape: the fit's mean squared error.
    mse: Option<f64>,
}

/// Design a sequence generator: the paper's tuning rules from `seqgen` (nodes, `t_isi`, steps,
/// drive ISIs or wanted dwells, …), and with `shape` its readout fitted to that target. The
/// answer is a job to submit. A bad parameter is refused naming it (`seqgen.nodes`, `shape`);
/// a design whose tuning runs would cost the service more than its budget is refused.
#[utoipa::path(post, path = "/v1/seqgen", tag = "jobs",
    request_body(content = DesignRequest, description = "`{\"seqgen\": {\"nodes\": 16, \"t_isi\": 10, \"steps\": 2000, …}, \"shape\": \"rose:5\"}`"),
    responses(
        (status = 200, description = "The designed job", body = Designed),
        (status = 400, description = "invalid_job: a parameter is out of range (`field` names it)", body = ApiError),
        (status = 413, description = "too_large: the body is over 1 MiB", body = ApiError),
        (status = 429, description = "quota_exceeded: the caller has a design running or waiting already (`field`: max_designs_per_user)", body = ApiError),
    ))]
pub(super) async fn design(State(service): State<Arc<Service>>, Extension(who): Caller, body: Body) -> Response {
    let bytes = match read_body(body, MAX_DESIGN_BODY).await {
        Ok(bytes) => bytes,
        Err(refusal) => return refusal,
    };
    let request: DesignRequest = match serde_json::from_slice(&bytes) {
        Ok(request) => request,
        Err(e) => return error(ErrorCode::BadRequest, format!("not a design request: {e}"), None),
    };
    if let Err(refused) = check_cost(&request) {
        return refusal(refused);
    }
    // The tuning runs use the service's CPU: one design at a time, one of each user in the line.
    static DESIGNS: Line = Line::new();
    let Some(turn) = DESIGNS.join(&who.user).await else {
        let message = "you have a design running or waiting here already: one at a time per user";
        return error(ErrorCode::QuotaExceeded, message, Some("max_designs_per_user".into()));
    };
    let designed = blocking(&service, move |_| {
        let designed = run_design(&request);
        drop(request);
        return_freed_memory();
        drop(turn);
        Ok(designed)
    });
    match designed.await {
        Ok(Ok(designed)) => (StatusCode::OK, Json(designed)).into_response(),
        Ok(Err(refused)) => refusal(refused),
        Err(refusal) => refusal,
    }
}

/// Give the memory a design's runs freed back to the system: glibc keeps freed heap in its
/// arenas (the batch runs' threads have one each), and an idle service would hold hundreds of
/// MB it no longer uses.
fn return_freed_memory() {
    #[cfg(all(target_os = "linux", target_env = "gnu"))]
    // SAFETY: malloc_trim only returns free pages of the allocator's own arenas to the system.
    unsafe {
        libc::malloc_trim(0);
    }
}

/// Refuse a design whose runs would cost more than [`DESIGN_BUDGET`], before any is made.
fn check_cost(request: &DesignRequest) -> Result<(), ApiError> {
    let r = &request.seqgen;
    let invalid = |field: &str, message: String| ApiError {
        code: ErrorCode::InvalidJob,
        message: format!("seqgen.{field}: {message}"),
        field: Some(format!("seqgen.{field}")),
    };
    if r.nodes > MAX_DESIGN_NODES {
        return Err(invalid("nodes", format!("{} nodes; a design made here has at most {MAX_DESIGN_NODES}", r.nodes)));
    }
    // Per-node lists are checked before any run (a wanted dwell's is used only after two batches).
    let lengths = [
        ("dwell", r.dwell.as_ref().and_then(s2_proto::PerNeuron::array_len)),
        ("speed_isi", r.speed_isi.as_ref().and_then(s2_proto::PerNeuron::array_len)),
        ("radius_isi", r.radius_isi.array_len()),
    ];
    for (field, len) in lengths {
        if let Some(len) = len.filter(|&len| len != r.nodes as usize) {
            return Err(invalid(field, format!("{len} entries for {} nodes", r.nodes)));
        }
    }
    // Copies of the network the design runs: the fit's batch, a wanted dwell's tuning curves
    // (two batches) and, per node, up to twelve correcting runs.
    let copies = 1
        + if request.shape.is_some() { 45 } else { 0 }
        + match &r.dwell {
            None => 0,
            Some(s2_proto::PerNeuron::Scalar(_)) => 90,
            Some(_) => 90 + 12,
        };
    let cost = copies * 8 * r.nodes as u64 * r.steps as u64;
    if cost > DESIGN_BUDGET {
        return Err(invalid(
            "steps",
            format!(
                "designing {} nodes over {} steps runs {copies} copies of the network ({cost} neuron-updates), more than the {DESIGN_BUDGET} a design may cost here: fewer steps or nodes, or design it with `s2 seqgen`",
                r.nodes, r.steps
            ),
        ));
    }
    Ok(())
}

fn run_design(request: &DesignRequest) -> Result<Designed, ApiError> {
    let params = request.seqgen.params().map_err(design_error)?;
    let Some(text) = &request.shape else {
        let design = seqgen::design(&params).map_err(design_error)?;
        return Ok(Designed { job: design.job, seqgen: params.design, targets: None, achieved: None, mse: None });
    };
    let shape_error = |message: String| ApiError {
        code: ErrorCode::InvalidJob,
        message: format!("shape: {message}"),
        field: Some("shape".into()),
    };
    let shape = Shape::parse(text).map_err(shape_error)?;
    let targets = shape.targets(params.design.nodes).map_err(shape_error)?;
    let fit = seqgen::fit(&params, &targets).map_err(design_error)?;
    let design = seqgen::design(&fit.apply(&params)).map_err(design_error)?;
    Ok(Designed {
        job: design.job,
        seqgen: params.design,
        targets: Some(fit.targets),
        achieved: Some(fit.achieved),
        mse: Some(fit.mse),
    })
}

/// A design refused, naming its parameter where it has one.
fn design_error(e: SeqGenError) -> ApiError {
    let field = match &e {
        SeqGenError::Parameter { field, .. } => Some(format!("seqgen.{field}")),
        _ => None,
    };
    ApiError { code: ErrorCode::InvalidJob, message: e.to_string(), field }
}

/// A completed sequence generator's polar trajectory, decoded from its spikes: its dwells (the
/// active WTA node and its readout spikes), one point per dwell (angle 2πi/N, radius the
/// readout rate over the largest), the direction of rotation and the dwell per node.
#[utoipa::path(get, path = "/v1/jobs/{id}/trajectory", tag = "jobs", params(("id" = String, Path, description = "The job's id")),
    responses(
        (status = 200, description = "The trajectory", body = Object),
        (status = 404, description = "not_found: no such job (also for another user's job), or the job is no sequence generator", body = ApiError),
        (status = 409, description = "not_completed: the job has no result (yet)", body = ApiError),
    ))]
pub(super) async fn trajectory(
    State(service): State<Arc<Service>>,
    Extension(who): Caller,
    JobId(id): JobId,
) -> Response {
    let outcome = blocking(&service, move |s| {
        let result = s.result(&who, &id)?;
        Ok((id, result))
    })
    .await;
    let (id, result) = match outcome {
        Ok(found) => found,
        Err(refusal) => return refusal,
    };
    let decoded = seqgen::wta_nodes(&result)
        .ok_or(seqgen::DecodeError::MissingPopulation(seqgen::names::WTA))
        .and_then(|nodes| seqgen::decode(&result, nodes, None));
    match decoded {
        Ok(trajectory) => (StatusCode::OK, Json(trajectory)).into_response(),
        // The job is there, its trajectory is not: a job that is no sequence generator has none.
        Err(e) => error(ErrorCode::NotFound, format!("job {id} is not a sequence generator: {e}"), None),
    }
}
