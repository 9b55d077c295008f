//! What each model is: its parameters ([`Param`]) and its definition ([`ModelDefinition`]:
//! name, image code, channels, the parameters it reads), the one unit every part reads.

use super::*;

/// A neuron parameter of [`Params`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Param {
    /// `theta`.
    Theta,
    /// `beta`.
    Beta,
    /// `bias`.
    Bias,
    /// `refractory`.
    Refractory,
    /// `alpha_exc`.
    AlphaExc,
    /// `alpha_inh`.
    AlphaInh,
    /// `alpha_gain`.
    AlphaGain,
    /// `v_reset`.
    VReset,
    /// `v_init`.
    VInit,
    /// `reset`.
    Reset,
    /// `alpha_adapt`.
    AlphaAdapt,
    /// `adapt_increment`.
    AdaptIncrement,
    /// `a`.
    A,
    /// `b`.
    B,
    /// `c`.
    C,
    /// `d`.
    D,
    /// `firing_prob`.
    FiringProb,
    /// `seed`.
    Seed,
    /// `e_exc`.
    EExc,
    /// `e_inh`.
    EInh,
    /// `g_unit_exc`.
    GUnitExc,
    /// `g_unit_inh`.
    GUnitInh,
    /// `rise_exc`.
    RiseExc,
    /// `rise_inh`.
    RiseInh,
}

impl Param {
    /// Every parameter, in the order of [`Params`]' fields.
    pub const ALL: [Param; 24] = [
        Param::Theta,
        Param::Beta,
        Param::Bias,
        Param::Refractory,
        Param::AlphaExc,
        Param::AlphaInh,
        Param::AlphaGain,
        Param::VReset,
        Param::VInit,
        Param::Reset,
        Param::AlphaAdapt,
        Param::AdaptIncrement,
        Param::A,
        Param::B,
        Param::C,
        Param::D,
        Param::FiringProb,
        Param::Seed,
        Param::EExc,
        Param::EInh,
        Param::GUnitExc,
        Param::GUnitInh,
        Param::RiseExc,
        Param::RiseInh,
    ];

    /// The parameter's name as written in JSON.
    pub fn name(self) -> &'static str {
        match self {
            Param::Theta => "theta",
            Param::Beta => "beta",
            Param::Bias => "bias",
            Param::Refractory => "refractory",
            Param::AlphaExc => "alpha_exc",
            Param::AlphaInh => "alpha_inh",
            Param::AlphaGain => "alpha_gain",
            Param::VReset => "v_reset",
            Param::VInit => "v_init",
            Param::Reset => "reset",
            Param::AlphaAdapt => "alpha_adapt",
            Param::AdaptIncrement => "adapt_increment",
            Param::A => "a",
            Param::B => "b",
            Param::C => "c",
            Param::D => "d",
            Param::FiringProb => "firing_prob",
            Param::Seed => "seed",
            Param::EExc => "e_exc",
            Param::EInh => "e_inh",
            Param::GUnitExc => "g_unit_exc",
            Param::GUnitInh => "g_unit_inh",
            Param::RiseExc => "rise_exc",
            Param::RiseInh => "rise_inh",
        }
    }

    /// The trace decay of a synaptic channel, which a model without that channel never reads.
    pub fn channel(self) -> Option<Receptor> {
        match self {
            Param::AlphaExc => Some(Receptor::Exc),
            Param::AlphaInh => Some(Receptor::Inh),
            Param::AlphaGain => Some(Receptor::Gain),
            _ => None,
        }
    }

    /// Whether `params` leaves this parameter at its default.
    pub fn is_default(self, params: &Params) -> bool {
        let default = Params::default();
        match self {
            Param::Theta => params.theta == default.theta,
            Param::Beta => params.beta == default.beta,
            Param::Bias => params.bias == default.bias,
            Param::Refractory => params.refractory == default.refractory,
            Param::AlphaExc => params.alpha_exc == default.alpha_exc,
            Param::AlphaInh => params.alpha_inh == default.alpha_inh,
            Param::AlphaGain => params.alpha_gain == default.alpha_gain,
            Param::VReset => params.v_reset == default.v_reset,
            Param::VInit => params.v_init == default.v_init,
            Param::Reset => params.reset == default.reset,
            Param::AlphaAdapt => params.alpha_adapt == default.alpha_adapt,
            Param::AdaptIncrement => params.adapt_increment == default.adapt_increment,
            Param::A => params.a == default.a,
            Param::B => params.b == default.b,
            Param::C => params.c == default.c,
            Param::D => params.d == default.d,
            Param::FiringProb => params.firing_prob == default.firing_prob,
            Param::Seed => params.seed == default.seed,
            Param::EExc => params.e_exc == default.e_exc,
            Param::EInh => params.e_inh == default.e_inh,
            Param::GUnitExc => params.g_unit_exc == default.g_unit_exc,
            Param::GUnitInh => params.g_unit_inh == default.g_unit_inh,
            Param::RiseExc => params.rise_exc == default.rise_exc,
            Param::RiseInh => params.rise_inh == default.rise_inh,
        }
    }
}

/// What a model is, read from its definition (the job's `Model` names it, this room defines it).
impl Model {
    /// What the model is: its name, code, channels and parameters (MODEL.md §2).
    pub fn definition(self) -> &'static ModelDefinition {
        match self {
            Model::Lif => &definitions::LIF,
            Model::LifGain => &definitions::LIF_GAIN,
            Model::LifGated => &definitions::LIF_GATED,
            Model::SpikeSource => &definitions::SPIKE_SOURCE,
            Model::Alif => &definitions::ALIF,
            Model::Izhikevich => &definitions::IZHIKEVICH,
            Model::LifProb => &definitions::LIF_PROB,
            Model::QuboNeuron => &definitions::QUBO_NEURON,
            Model::LifCond => &definitions::LIF_COND,
            Model::LifAlpha => &definitions::LIF_ALPHA,
        }
    }

    /// Receptor channels a projection may target on this model.
    pub fn receptors(self) -> &'static [Receptor] {
        self.definition().receptors
    }

    /// The model's name as written in JSON, e.g. `lif_gain`.
    pub fn name(self) -> &'static str {
        self.definition().name
    }
}

/// A neuron model as one unit: what a job may say of it and how the board knows it. Its
/// arithmetic is MODEL.md's section of its name, implemented once per engine layer (the CPU
/// engines through this module's functions, the PE program through its model table).
#[derive(Debug, PartialEq, Eq)]
pub struct ModelDefinition {
    /// The model's name in a job, e.g. `lif_gain`.
    pub name: &'static str,
    /// The model's code in a PE image (`services/board/LAYOUT.md`) and in the PE program's
    /// model table.
    pub code: u8,
    /// The channels a projection may target.
    pub receptors: &'static [Receptor],
    /// The parameters the model reads; a job gives the others their defaults.
    pub params: &'static [Param],
    /// Whether its steps 4–6 are [`membrane_step`]'s (the lif family): what the fast engine's
    /// block classes, common state and whole-network formula are proven for.
    pub lif_membrane: bool,
}

impl ModelDefinition {
    /// Whether the model has neurons with a membrane (every model but `spike_source`).
    pub fn has_membrane(&self) -> bool {
        !self.params.is_empty()
    }
}

/// The definition of every model ([`Model::definition`]).
pub mod definitions {
    use super::{ModelDefinition, Param};
    use crate::job::Receptor::{Exc, Gain, Inh};

    /// What every membrane model reads.
    macro_rules! membrane_params {
        ($($more:expr),*) => {
            &[Param::Theta, Param::Beta, Param::Bias, Param::Refractory, Param::VReset, Param::VInit, Param::Reset, $($more),*]
        };
    }

    /// MODEL.md §2, `lif`.
    pub const LIF: ModelDefinition = ModelDefinition {
        name: "lif",
        code: 0,
        receptors: &[Exc, Inh],
        params: membrane_params!(Param::AlphaExc, Param::AlphaInh),
        lif_membrane: true,
    };
    /// MODEL.md §2, `lif_gain`.
    pub const LIF_GAIN: ModelDefinition = ModelDefinition {
        name: "lif_gain",
        code: 1,
        receptors: &[Exc, Gain],
        params: membrane_params!(Param::AlphaExc, Param::AlphaGain),
        lif_membrane: true,
    };
    /// MODEL.md §2, `lif_gated`.
    pub const LIF_GATED: ModelDefinition = ModelDefinition {
        name: "lif_gated",
        code: 2,
        receptors: &[Exc, Inh, Gain],
        params: membrane_params!(Param::AlphaExc, Param::AlphaInh, Param::AlphaGain),
        lif_membrane: true,
    };
    /// MODEL.md §2, `spike_source`.
    pub const SPIKE_SOURCE: ModelDefinition =
        ModelDefinition { name: "spike_source", code: 3, receptors: &[], params: &[], lif_membrane: false };
    /// MODEL.md §2, `alif`.
    pub const ALIF: ModelDefinition = ModelDefinition {
        name: "alif",
        code: 4,
        receptors: &[Exc, Inh],
        params: membrane_params!(Param::AlphaExc, Param::AlphaInh, Param::AlphaAdapt, Param::AdaptIncrement),
        lif_membrane: false,
    };
    /// MODEL.md §2, `izhikevich`: its own membrane, threshold and reset.
    pub const IZHIKEVICH: ModelDefinition = ModelDefinition {
        name: "izhikevich",
        code: 5,
        receptors: &[Exc, Inh],
        params: &[Param::Bias, Param::VInit, Param::AlphaExc, Param::AlphaInh, Param::A, Param::B, Param::C, Param::D],
        lif_membrane: false,
    };
    /// MODEL.md §2, `lif_prob`.
    pub const LIF_PROB: ModelDefinition = ModelDefinition {
        name: "lif_prob",
        code: 6,
        receptors: &[Exc, Inh],
        params: membrane_params!(Param::AlphaExc, Param::AlphaInh, Param::FiringProb, Param::Seed),
        lif_membrane: false,
    };
    /// MODEL.md §2, `qubo_neuron`: its own membrane, without bias or refractory period.
    pub const QUBO_NEURON: ModelDefinition = ModelDefinition {
        name: "qubo_neuron",
        code: 7,
        receptors: &[Exc, Inh],
        params: &[
            Param::Theta,
            Param::Beta,
            Param::VReset,
            Param::VInit,
            Param::Reset,
            Param::AlphaExc,
            Param::AlphaInh,
            Param::Seed,
        ],
        lif_membrane: false,
    };
    /// MODEL.md §2, `lif_cond`: `lif`'s steps 4–6 with a drive that depends on the membrane.
    pub const LIF_COND: ModelDefinition = ModelDefinition {
        name: "lif_cond",
        code: 8,
        receptors: &[Exc, Inh],
        params: membrane_params!(
            Param::AlphaExc,
            Param::AlphaInh,
            Param::EExc,
            Param::EInh,
            Param::GUnitExc,
            Param::GUnitInh
        ),
        lif_membrane: false,
    };
    /// MODEL.md §2, `lif_alpha`: `lif`'s steps 4–6, each channel a rise and a current.
    pub const LIF_ALPHA: ModelDefinition = ModelDefinition {
        name: "lif_alpha",
        code: 9,
        receptors: &[Exc, Inh],
        params: membrane_params!(Param::AlphaExc, Param::AlphaInh, Param::RiseExc, Param::RiseInh),
        lif_membrane: false,
    };
}
