//! A job mapped without running it (`POST /v1/map`): where its populations would sit on a
//! board's PEs and what memory they would take, or, for a job that does not fit, the
//! population that does not.

use crate::job::Job;
use serde::{Deserialize, Serialize};

/// A request to map a job onto a board without running it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[serde(deny_unknown_fields)]
pub struct MapRequest {
    /// The board to map onto, by its kind: `1` (one chip), `2x2` or `48` (chips). Default: the
    /// board of the service asked; a service without a board needs it.
    #[serde(default)]
    pub board: Option<String>,
    /// The job; it is validated first, as at submission.
    pub job: Job,
}

/// Where a job's neurons would sit on a board and the memory they would take.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
pub struct MappingReport {
    /// The board's kind: `1`, `2x2` or `48`.
    pub board: String,
    /// Chips the job's PEs are on.
    pub chips: u32,
    /// PEs the job takes.
    pub pes: u32,
    /// PEs of the board for users.
    pub user_pes: u32,
    /// SRAM of each PE for an application, in bytes.
    pub sram_bytes_per_pe: u32,
    /// The largest PE image, in bytes.
    pub largest_pe_bytes: u32,
    /// DRAM the recordings take, in bytes.
    pub dram_bytes: u64,
    /// Each population's share, in the network's order.
    pub populations: Vec<PopulationMapping>,
}

/// One population's PEs in a [`MappingReport`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
pub struct PopulationMapping {
    /// The population's name.
    pub name: String,
    /// PEs its neurons are split over.
    pub pes: u32,
    /// Most of its neurons on one PE.
    pub neurons_per_pe: u32,
    /// The largest image of its PEs, in bytes.
    pub largest_pe_bytes: u32,
}
