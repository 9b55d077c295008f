#!/usr/bin/env python3
"""An independent implementation of proto/MODEL.md, written from that file alone.

Usage: model.py JOB.json > OUT.json
Prints {"spikes": [[step, population, neuron], ...], "voltages": [[population, neuron, [bits...]], ...]}
with voltages as binary32 bit patterns. The end-to-end test `tests/e2e/model_conformance.rs` runs it
on random jobs and compares with `s2 run`, spike for spike and bit for bit.
"""

import json
import math
import struct
import sys

M64 = (1 << 64) - 1
MIN_NORMAL = 2.0**-126


def f32(x):
    """Round a binary64 value to binary32 (nearest, ties to even)."""
    try:
        return struct.unpack("<f", struct.pack("<f", x))[0]
    except OverflowError:
        return math.copysign(math.inf, x)


def bits(x):
    return struct.unpack("<I", struct.pack("<f", x))[0]


def flush(x):
    if x != x:
        return math.nan  # the canonical NaN, 0x7fc00000
    return 0.0 if abs(x) < MIN_NORMAL else x


def mul(a, b):
    return f32(a * b)


def add(a, b):
    return f32(a + b)


def sub(a, b):
    return f32(a - b)


def mix(z):
    z = ((z ^ (z >> 30)) * 0xBF58476D1CE4E5B9) & M64
    z = ((z ^ (z >> 27)) * 0x94D049BB133111EB) & M64
    return z ^ (z >> 31)


G = 0x9E3779B97F4A7C15


def stream(seed, i):
    """Neuron i's own stream of draws."""
    return mix((seed + G * (i + 1)) & M64)


def draw(seed, i, t):
    return mix((stream(seed, i) + G * (t + 1)) & M64) >> 32


def normal(seed, i, t):
    """MODEL.md section 6's normal draw: twelve 16-bit uniforms of three words, less their mean."""
    n = stream(seed, i)
    total = -393210
    for k in range(3):
        w = mix((n + G * (3 * t + k + 1)) & M64)
        total += sum((w >> (16 * j)) & 0xFFFF for j in range(4))
    return total / 65536.0


SINE_BITS = (0x3FC90FDA, 0xBF255DDB, 0x3DA333D4, 0xBB991C17, 0x391E4C4E)
SINE = [struct.unpack("<f", struct.pack("<I", c))[0] for c in SINE_BITS]


def sine(x):
    """sin(2 pi x / 2^32) by section 6b's integers and polynomial."""
    q, r = x >> 30, x & 0x3FFFFFFF
    if q & 1:
        r = 0x40000000 - r
    y = mul(f32(float(r)), 2.0**-30)
    z = mul(y, y)
    c1, c3, c5, c7, c9 = SINE
    s = mul(y, add(c1, mul(z, add(c3, mul(z, add(c5, mul(z, add(c7, mul(z, c9)))))))))
    return -s if q >= 2 else s


def current(source, i, t):
    """An injected current's value at step t for neuron i (section 6b)."""
    ((kind, c),) = source.items()
    if kind == "steps":
        value = 0.0
        for change in c:
            if change["step"] <= t:
                value = f32(change["amplitude"])
        return value
    stop = c.get("stop")
    if t < c.get("start", 0) or (stop is not None and t >= stop):
        return 0.0
    if kind == "sine":
        turns = (c.get("phase", 0) + c["frequency"] * (t - c.get("start", 0))) % 2**32
        return flush(add(f32(c.get("offset", 0.0)), mul(f32(c["amplitude"]), sine(turns))))
    draw_number = (t - c.get("start", 0)) // c.get("interval", 1)
    return flush(add(f32(c["mean"]), mul(f32(c["stdev"]), normal(c["seed"], i, draw_number))))


def per(value, i):
    return value[i] if isinstance(value, list) else value


def periodic_fires(t, start, stop, isi, phase):
    return isi > 0 and start <= t < stop and t >= start + phase and (t - start - phase) % isi == 0


def fires(gen, i, t, ready):
    """Whether generator `gen` fires neuron i at step t; `ready[i]` is the step from which a
    poisson_refractory generator's dead time lets neuron i fire."""
    ((kind, g),) = gen.items()
    if kind == "times":
        return any(e["neuron"] == i and t in e["steps"] for e in g)
    if kind == "periodic":
        stop = g.get("stop")
        return periodic_fires(
            t, g.get("start", 0), math.inf if stop is None else stop, per(g["isi"], i), per(g.get("phase", 0), i)
        )
    if kind == "schedule":
        return any(periodic_fires(t, s["from"], s["to"], per(s["isi"], i), per(s.get("phase", 0), i)) for s in g)
    if kind == "poisson":
        stop = g.get("stop")
        stop = math.inf if stop is None else stop
        threshold = math.floor(per(g["p"], i) * 4294967296.0)
        return g.get("start", 0) <= t < stop and draw(g["seed"], i, t) < threshold
    if kind == "poisson_refractory":
        stop = g.get("stop")
        stop = math.inf if stop is None else stop
        threshold = math.floor(per(g["p"], i) * 4294967296.0)
        if g.get("start", 0) <= t < stop and t >= ready[i] and draw(g["seed"], i, t) < threshold:
            ready[i] = min(t + 1 + per(g["refractory"], i), 2**32 - 1)
            return True
        return False
    raise ValueError(kind)


CHANNELS = ["exc", "inh", "gain"]
DEFAULTS = {
    "theta": 1.0,
    "beta": 0.0,
    "bias": 0.0,
    "refractory": 0,
    "alpha_exc": 0.0,
    "alpha_inh": 0.0,
    "alpha_gain": 0.0,
    "v_reset": 0.0,
    "v_init": 0.0,
    "reset": "v_reset",
    "alpha_adapt": 0.0,
    "adapt_increment": 0.0,
    "a": 0.02,
    "b": 0.2,
    "c": -65.0,
    "d": 2.0,
    "firing_prob": 1.0,
    "seed": 0,
    "e_exc": 4.0,
    "e_inh": -1.0,
    "g_unit_exc": 0.01,
    "g_unit_inh": 0.01,
    "rise_exc": 0.0,
    "rise_inh": 0.0,
}
WHOLE = {"refractory", "reset", "seed"}


def main():
    job = json.load(open(sys.argv[1]))
    pops = job["network"]["populations"]
    index = {p["name"]: k for k, p in enumerate(pops)}
    neurons = []  # (pop, i)
    base = []
    for k, p in enumerate(pops):
        base.append(len(neurons))
        for i in range(p["size"]):
            neurons.append((k, i))
    state = []
    for k, i in neurons:
        p = pops[k]
        params = dict(DEFAULTS)
        params.update(p.get("params", {}))
        q = {name: (per(v, i) if name in WHOLE else f32(per(v, i))) for name, v in params.items()}
        u = flush(mul(q["b"], q["v_init"])) if p["model"] == "izhikevich" else 0.0
        state.append(
            {
                "q": q,
                "v": q["v_init"],
                "s": [0.0, 0.0, 0.0],
                "rise": [0.0, 0.0],
                "a": 0.0,
                "u": u,
                "r": 0,
                "ring": [[0] * 8 for _ in CHANNELS],
            }
        )
    synapses = [[] for _ in neurons]
    for proj in job["network"].get("projections", []):
        pre, post = index[proj["pre"]], index[proj["post"]]
        c = CHANNELS.index(proj["receptor"])
        n_pre, n_post = pops[pre]["size"], pops[post]["size"]
        ((kind, con),) = proj["connector"].items()
        pairs = []
        if kind == "one_to_one":
            pairs = [(i, i, con["weight"], con.get("delay", 0)) for i in range(n_pre)]
        elif kind == "ring_shift":
            pairs = [(i, (i + con["offset"]) % n_post, con["weight"], con.get("delay", 0)) for i in range(n_pre)]
        elif kind == "all_to_all":
            pairs = [
                (i, j, con["weight"], con.get("delay", 0))
                for i in range(n_pre)
                for j in range(n_post)
                if con.get("allow_self", False) or i != j
            ]
        elif kind == "list":
            pairs = [(s["pre"], s["post"], s["weight"], s.get("delay", 0)) for s in con]
        for i, j, w, d in pairs:
            synapses[base[pre] + i].append((base[post] + j, c, w, d))
    stimulus = {}
    for s in job.get("stimulus", []):
        size = pops[index[s["population"]]]["size"]
        stimulus.setdefault(index[s["population"]], []).extend((g, [0] * size) for g in s["generators"])

    # Per neuron of a population with injected currents, the sources that reach it, in job order.
    injected = {}
    for c in job.get("currents", []):
        k = index[c["population"]]
        for i in range(pops[k]["size"]):
            injected.setdefault(base[k] + i, [])
        reached = c.get("neurons")
        for i in range(pops[k]["size"]) if reached is None else reached:
            injected[base[k] + i].append(c["source"])

    recorded = []
    for k, p in enumerate(pops):
        rec = p.get("record", {}).get("voltages", "none")
        chosen = [] if rec == "none" else list(range(p["size"])) if rec == "all" else rec["neurons"]
        recorded.extend((k, i) for i in chosen)
    traces = {key: [] for key in recorded}
    spikes = []
    for t in range(job["run"]["steps"]):
        fired = []
        for g, (k, i) in enumerate(neurons):
            model = pops[k]["model"]
            if model == "spike_source":
                # Every generator is asked: a dead time follows the generator's own spikes.
                spiked = [fires(gen, i, t, ready) for gen, ready in stimulus.get(k, [])].count(True) > 0
            else:
                st, q = state[g], state[g]["q"]
                for c, name in enumerate(CHANNELS):
                    inp = st["ring"][c][t % 8]
                    st["ring"][c][t % 8] = 0
                    decay = q["alpha_" + name]
                    if model == "lif_alpha" and c < 2:
                        # The current rises from the rise of the step before, then the rise takes the input.
                        st["s"][c] = flush(add(mul(decay, st["s"][c]), mul(decay, st["rise"][c])))
                        st["rise"][c] = flush(add(mul(decay, st["rise"][c]), f32(float(inp))))
                    else:
                        st["s"][c] = flush(add(mul(decay, st["s"][c]), f32(float(inp))))
                e, h, gn = st["s"]
                gated = {"lif_gain": False, "lif_gated": True}
                if model in gated:
                    drive = sub(mul(e, gn), h) if gated[model] else mul(e, gn)
                elif model in ("lif", "alif", "izhikevich", "lif_prob", "qubo_neuron"):
                    drive = sub(e, h)
                elif model == "lif_cond":
                    v = st["v"]
                    excitation = mul(mul(q["g_unit_exc"], e), sub(q["e_exc"], v))
                    drive = add(excitation, mul(mul(q["g_unit_inh"], h), sub(q["e_inh"], v)))
                elif model == "lif_alpha":
                    rise_e, rise_h = st["rise"]
                    drive = sub(add(e, mul(q["rise_exc"], rise_e)), add(h, mul(q["rise_inh"], rise_h)))
                else:
                    raise ValueError(f"unknown model {model}")
                drive = flush(drive)
                bias = q["bias"]
                if g in injected:
                    total = 0.0
                    for source in injected[g]:
                        total = flush(add(total, current(source, i, t)))
                    bias = flush(add(bias, total))
                if model == "izhikevich":
                    current_in, u, v = add(drive, bias), st["u"], st["v"]
                    for _ in range(2):
                        quadratic = add(add(mul(mul(f32(0.04), v), v), mul(5.0, v)), 140.0)
                        v = flush(add(v, mul(0.5, add(sub(quadratic, u), current_in))))
                    u = flush(add(u, mul(q["a"], sub(mul(q["b"], v), u))))
                    spiked = v >= 30.0
                    st["v"], st["u"] = (q["c"], flush(add(u, q["d"]))) if spiked else (v, u)
                    if spiked:
                        fired.append(g)
                        if pops[k].get("record", {}).get("spikes", True):
                            spikes.append([t, k, i])
                    continue
                if model == "qubo_neuron":
                    v, theta = st["v"], q["theta"]
                    noise = add(mul(f32(0.1), theta), mul(theta, normal(q["seed"], i, t)))
                    cubic = mul(mul(f32(0.15), v), sub(mul(v, v), 1.0))
                    v = flush(add(sub(sub(mul(q["beta"], v), mul(f32(0.1), drive)), cubic), noise))
                    spiked = v >= theta
                    if spiked:
                        v = {"v_reset": q["v_reset"], "subtract": flush(sub(v, theta)), "zero": 0.0}[q["reset"]]
                    st["v"] = v
                    if spiked:
                        fired.append(g)
                        if pops[k].get("record", {}).get("spikes", True):
                            spikes.append([t, k, i])
                    continue
                threshold = q["theta"]
                if model == "alif":
                    st["a"] = flush(mul(q["alpha_adapt"], st["a"]))
                    threshold = add(q["theta"], st["a"])
                spiked = False
                if st["r"] > 0:
                    st["r"] -= 1
                else:
                    v = flush(add(add(mul(q["beta"], st["v"]), drive), bias))
                    drawn = model != "lif_prob" or draw(q["seed"], i, t) < math.floor(q["firing_prob"] * 4294967296.0)
                    if v >= threshold and drawn:
                        spiked = True
                        st["v"] = {"v_reset": q["v_reset"], "subtract": flush(sub(v, threshold)), "zero": 0.0}[
                            q["reset"]
                        ]
                        st["r"] = q["refractory"]
                        if model == "alif":
                            st["a"] = flush(add(st["a"], q["adapt_increment"]))
                    else:
                        st["v"] = v
            if spiked:
                fired.append(g)
                if pops[k].get("record", {}).get("spikes", True):
                    spikes.append([t, k, i])
        for g in fired:
            for post, c, w, d in synapses[g]:
                state[post]["ring"][c][(t + 1 + d) % 8] += w
        for k, i in recorded:
            traces[(k, i)].append(bits(state[base[k] + i]["v"]))
    print(json.dumps({"spikes": spikes, "voltages": [[pops[k]["name"], i, traces[(k, i)]] for k, i in recorded]}))


if __name__ == "__main__":
    main()
