"""py-spinnaker2's neuron models as s2gate's (docs/SPINNAKER2.md): names, parameter keys and
defaults, the synapse format of each variant, and the translation of a population's ``params``
into a job's population or stimulus. The arithmetic is MODEL.md's, bit for bit the board's."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Dict, Mapping, Optional, Tuple

import numpy as np

from ..errors import S2Error


class Unsupported(S2Error, ValueError):
    """What s2gate does not run of py-spinnaker2, named (a ValueError, as py-spinnaker2 raises for
    an unsupported neuron model)."""

    code = "unsupported"


#: No default: the key must be given (py-spinnaker2's default is not documented).
REQUIRED = object()


@dataclass(frozen=True)
class SynapseFormat:
    """A variant's synapse word: the largest weight magnitude, the largest delay, and the job's
    weight format."""

    max_weight: int
    max_delay: int
    weights: str = "int8"


#: The chip's synapse words (py-spinnaker2 v0.8: 4-bit weights and 3-bit delays; 7-bit weights
#: without delays; 5-bit for 1024 neurons per core; 20-bit for _32bit).
WITH_DELAY = SynapseFormat(15, 7)
NO_DELAY = SynapseFormat(127, 0)
NO_DELAY_1024 = SynapseFormat(31, 0)
WIDE = SynapseFormat(1_048_575, 7, "int21")
VARIANTS = {"": WITH_DELAY, "_no_delay": NO_DELAY, "_no_delay_1024": NO_DELAY_1024, "_32bit": WIDE}

RESETS = {"reset_by_subtraction": "subtract", "reset_to_v_reset": "v_reset"}
#: Parameters that are one value for the population.
GLOBAL = {"reset", "seed", "Tref"}
#: The older spelling of t_refract that s2_nir and older scripts write.
ALIASES = {"t_refrac": "t_refract"}


@dataclass(frozen=True)
class NeuronModel:
    """One of py-spinnaker2's base models, our model ``model``, and the variants it has; ``keys``
    names, for each of its keys, the job parameter it becomes and its default."""

    model: str
    keys: Mapping[str, Tuple[str, Any]]
    variants: Tuple[str, ...]

    @property
    def defaults(self) -> Dict[str, Any]:
        return {key: default for key, (_, default) in self.keys.items()}

    def job_key(self, key: str) -> str:
        """The job parameter a py-spinnaker2 key becomes."""
        return self.keys[key][0]

    def script_key(self, job_key: str) -> str:
        """The py-spinnaker2 key a job parameter came from."""
        return next((key for key, (ours, _) in self.keys.items() if ours == job_key), job_key)


#: lif's documented keys and defaults (py-spinnaker2 v0.8.5), shared by the lif family.
LIF_KEYS = {
    "threshold": ("theta", 1.0),
    "alpha_decay": ("beta", 0.8),
    "i_offset": ("bias", 0.0),
    "v_init": ("v_init", 0.0),
    "v_reset": ("v_reset", 0.0),
    "reset": ("reset", "reset_by_subtraction"),
}
REFRACT = {"t_refract": ("refractory", REQUIRED)}

NEURON_MODELS: Dict[str, NeuronModel] = {
    "lif": NeuronModel("lif", LIF_KEYS, ("", "_no_delay", "_no_delay_1024", "_32bit")),
    "lif_curr_exp": NeuronModel(
        "lif",
        {**LIF_KEYS, "exc_decay": ("alpha_exc", REQUIRED), "inh_decay": ("alpha_inh", REQUIRED), **REFRACT},
        ("", "_no_delay", "_32bit"),
    ),
    "alif": NeuronModel(
        "alif",
        {
            **LIF_KEYS,
            "threshold_adp_inc": ("adapt_increment", REQUIRED),
            "threshold_adp_decay": ("alpha_adapt", REQUIRED),
            **REFRACT,
        },
        ("", "_no_delay", "_no_delay_1024", "_32bit"),
    ),
    "lif_prob": NeuronModel(
        "lif_prob",
        {**LIF_KEYS, "firing_prob": ("firing_prob", REQUIRED), "seed": ("seed", 42)},
        ("", "_no_delay", "_no_delay_1024", "_32bit"),
    ),
    "izhikevich": NeuronModel(
        "izhikevich",
        {
            "recovery_decay": ("a", REQUIRED),
            "recovery_sensitivity": ("b", REQUIRED),
            "v_reset": ("c", REQUIRED),
            "reset_recovery_increment": ("d", REQUIRED),
            "i_offset": ("bias", 0.0),
            "v_init": ("v_init", REQUIRED),
        },
        ("", "_32bit"),
    ),
    # The chip draws qubo_neuron's noise from the PE's hardware generator; s2gate's is
    # counter-based, from ``seed`` (s2gate's key), so a run repeats exactly.
    "qubo_neuron": NeuronModel(
        "qubo_neuron",
        {
            "threshold": ("theta", REQUIRED),
            "alpha_decay": ("beta", REQUIRED),
            "v_reset": ("v_reset", 0.0),
            "reset": ("reset", "reset_to_v_reset"),
            "v_init": ("v_init", 0.0),
            "seed": ("seed", 0),
        },
        ("", "_32bit"),
    ),
}
SOURCES = ("spike_list", "poisson_process")


def neuron_model(name: str) -> Tuple[NeuronModel, SynapseFormat]:
    """The base model and synapse format of a py-spinnaker2 model name, e.g. ``lif_no_delay``."""
    for base, model in NEURON_MODELS.items():
        for variant in model.variants:
            if name == base + variant:
                return model, VARIANTS[variant]
    known = sorted([b + v for b, m in NEURON_MODELS.items() for v in m.variants] + list(SOURCES))
    raise Unsupported(f"neuron model {name!r} is not run by s2gate; it runs {', '.join(known)}", field="neuron_model")


def _per_neuron(key: str, value: Any, size: int, where: str) -> Any:
    if isinstance(value, (list, tuple, np.ndarray)):
        values = np.asarray(value, dtype=float).ravel()
        if values.size != size:
            raise Unsupported(f"{where}: {key} has {values.size} values for {size} neurons", field=key)
        return values.tolist()
    return value


def population_params(
    name: str, neuron_model_name: str, size: int, params: Mapping[str, Any], receives: Tuple[bool, bool]
) -> Dict[str, Any]:
    """The job's ``params`` for population ``name`` of ``neuron_model_name``: every key known,
    every unknown or undocumented default refused naming it. ``receives`` says whether the
    population gets excitatory and inhibitory input (a decay without input is never read)."""
    model, _ = neuron_model(neuron_model_name)
    where = f"population {name!r} ({neuron_model_name})"
    given = {ALIASES.get(k, k): v for k, v in dict(params).items()}
    unknown = sorted(set(given) - set(model.defaults))
    if unknown:
        raise Unsupported(
            f"{where}: unknown parameter {unknown[0]!r}; {neuron_model_name} takes {', '.join(model.defaults)}",
            field=unknown[0],
        )
    values = dict(model.defaults)
    values.update(given)
    for channel, decay in zip(receives, ("exc_decay", "inh_decay")):
        if decay in values and values[decay] is REQUIRED and not channel:
            values[decay] = 0.0  # never read: no projection reaches the channel
    missing = [k for k, v in values.items() if v is REQUIRED]
    if missing:
        raise Unsupported(
            f"{where}: give {missing[0]!r}: s2gate does not know py-spinnaker2's default for it", field=missing[0]
        )
    for key in GLOBAL & set(values):
        if isinstance(values[key], (list, tuple, np.ndarray)):
            raise Unsupported(f"{where}: {key} is one value for the population", field=key)
    if "reset" in values:
        if values["reset"] not in RESETS:
            raise Unsupported(f"{where}: reset {values['reset']!r} is none of {', '.join(RESETS)}", field="reset")
        values["reset"] = RESETS[values["reset"]]
    if "t_refract" in values:
        values["t_refract"] = _whole(values["t_refract"], "t_refract", where)
    return {model.job_key(k): _per_neuron(k, v, size, where) for k, v in values.items()}


def _whole(value: Any, key: str, where: str) -> Any:
    values = np.asarray(value, dtype=float)
    if np.any(values != np.floor(values)) or np.any(values < 0):
        raise Unsupported(f"{where}: {key} must be whole steps ≥ 0", field=key)
    return values.astype(int).tolist() if values.ndim else int(values)


def source_stimulus(name: str, neuron_model_name: str, size: int, params: Mapping[str, Any]) -> Optional[dict]:
    """The job's stimulus entry of a ``spike_list`` or ``poisson_process`` population."""
    where = f"population {name!r} ({neuron_model_name})"
    if neuron_model_name == "spike_list":
        times = []
        for neuron, steps in dict(params).items():
            if not 0 <= int(neuron) < size:
                raise Unsupported(f"{where}: neuron {neuron} is outside 0..{size - 1}", field="params")
            steps = np.asarray(list(steps), dtype=float)
            if np.any(steps != np.floor(steps)) or np.any(steps < 0):
                raise Unsupported(f"{where}: spike times are whole time steps ≥ 0", field="params")
            if steps.size:
                times.append({"neuron": int(neuron), "steps": sorted({int(t) for t in steps})})
        return {"population": name, "generators": [{"times": times}]} if times else None
    given = dict(params)
    unknown = sorted(set(given) - {"p", "Tref", "seed"})
    if unknown:
        raise Unsupported(
            f"{where}: unknown parameter {unknown[0]!r}; poisson_process takes p, Tref, seed", field=unknown[0]
        )
    if "p" not in given:
        raise Unsupported(f"{where}: give 'p', the spike probability per step", field="p")
    p = _per_neuron("p", given["p"], size, where)
    refractory = _whole(given.get("Tref", 0), "Tref", where)
    seed = int(given.get("seed", 0))
    generator = (
        {"poisson": {"p": p, "seed": seed}}
        if refractory == 0
        else {"poisson_refractory": {"p": p, "seed": seed, "refractory": refractory}}
    )
    return {"population": name, "generators": [generator]}
