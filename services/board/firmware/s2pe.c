/*
 * The s2gate PE program (see s2pe.h). It reads everything from its memory image, laid out as
 * services/board/LAYOUT.md says, and computes by proto/MODEL.md: IEEE binary32, every operation
 * rounded once (built with -ffp-contract=off, never with fast-math), the flush rule written out
 * below, the counter-based Poisson source in integer arithmetic.
 *
 * Fields that the layout does not align are read through memcpy, which compiles to one load on
 * the Cortex-M4F (unaligned LDR) and on x86-64; the population table and the state region are
 * word-aligned and read as structs.
 */
#include "s2pe.h"
#include "hal.h"

#include <stddef.h>
#include <string.h>

enum { REGION_TIMER = 1, REGION_ROUTING, REGION_PARAMS, REGION_TABLE, REGION_ROWS, REGION_STIMULUS,
       REGION_RECORDING, REGION_STATE, REGIONS = 9 };
enum { KIND_NEURONS = 0, KIND_SOURCES = 1 };
enum { MODEL_LIF = 0, MODEL_LIF_GAIN = 1, MODEL_LIF_GATED = 2, MODEL_SPIKE_SOURCE = 3, MODEL_ALIF = 4, MODEL_IZHIKEVICH = 5,
       MODEL_LIF_PROB = 6, MODEL_QUBO_NEURON = 7, MODEL_LIF_COND = 8, MODEL_LIF_ALPHA = 9, MODELS = 10 };
enum { ROW_ONE_TO_ONE = 0, ROW_RING_SHIFT = 1, ROW_ALL_TO_ALL = 2, ROW_LIST = 3, ROW_WIDE_LIST = 4 };
enum { PROGRAM_STORED = 0, PROGRAM_PERIODIC = 1, PROGRAM_POISSON = 2, PROGRAM_POISSON_REFRACTORY = 3 };
enum { CURRENT_STEPS = 0, CURRENT_SINE = 1, CURRENT_NOISE = 2 };
/* Bytes of a sine's and a noise's values after their targets (LAYOUT.md, "Stimulus"). */
#define SINE_BYTES 24u
#define NOISE_BYTES 32u

#define HEADER_BYTES 84u
#define MAX_NEURONS 256u
#define CHANNELS 3u
#define SLOTS 8u
#define MEMBRANE_RECORD_BYTES 40u
/* The records of the models that add to the membrane's (LAYOUT.md). */
#define ALIF_RECORD_BYTES (MEMBRANE_RECORD_BYTES + 8u)
#define IZHIKEVICH_RECORD_BYTES (MEMBRANE_RECORD_BYTES + 16u)
#define LIF_PROB_RECORD_BYTES (MEMBRANE_RECORD_BYTES + 20u)
#define QUBO_NEURON_RECORD_BYTES (MEMBRANE_RECORD_BYTES + 12u)
#define LIF_COND_RECORD_BYTES (MEMBRANE_RECORD_BYTES + 16u)
#define LIF_ALPHA_RECORD_BYTES (MEMBRANE_RECORD_BYTES + 8u)
#define RESET_SUBTRACTS 1u
#define TABLE_ENTRY_BYTES 32u
#define RECORDING_FIXED_BYTES 27u
/* A tick no run reaches: runs are at most 2^32 - 1 ticks long, the last one 2^32 - 2. */
#define NEVER 0xFFFFFFFFu
#define KEY_PE_MASK 0xFFFFFF00u

/* One population-table entry (LAYOUT.md), 32 bytes, word-aligned. */
struct table_entry {
    uint32_t key, mask;
    uint8_t channel, delay, row, unused;
    int32_t weight; /* of its projection's format: int8 or int21 */
    int32_t a;
    uint32_t b, c, d;
};

/* The PE's part of the state region. */
struct pe_state {
    uint32_t tick;                    /* the next tick to run */
    uint32_t silenced_from;           /* source programs fire only before this tick */
    uint32_t fired_low, fired_high;   /* spikes of this PE so far, a u64 in two words */
    uint32_t fired_bits[MAX_NEURONS / 32];    /* this tick's spikes */
    uint32_t injected_bits[MAX_NEURONS / 32]; /* host injections for the coming tick */
    int32_t broadcast[CHANNELS][SLOTS];       /* all-to-all input, one counter for every neuron */
    /* The last packet's source PE key and the index of its first table entry: a PE's spikes
     * arrive one after another, so most packets skip the table's search. */
    uint32_t last_source, last_entry;
};

/* One neuron's state after the PE's. */
struct neuron_state {
    float v;
    float trace[CHANNELS];
    uint32_t refractory_left;
    float second;               /* the model's second variable: alif's adaptation a, izhikevich's u,
                                 * lif_alpha's inhibitory rise (its excitatory rise: trace[2]) */
    int32_t ring[CHANNELS][SLOTS];
};

_Static_assert(sizeof(struct table_entry) == TABLE_ENTRY_BYTES, "table entry layout");
_Static_assert(sizeof(struct pe_state) == S2PE_STATE_BYTES_PER_PE, "PE state layout");
_Static_assert(sizeof(struct neuron_state) == S2PE_STATE_BYTES_PER_NEURON, "neuron state layout");

static uint32_t rd16(const uint8_t *p) { uint16_t v; memcpy(&v, p, 2); return v; }
static uint32_t rd32(const uint8_t *p) { uint32_t v; memcpy(&v, p, 4); return v; }
static uint64_t rd64(const uint8_t *p) { uint64_t v; memcpy(&v, p, 8); return v; }
static float rdf(const uint8_t *p) { float v; memcpy(&v, p, 4); return v; }

static uint32_t region_offset(const uint8_t *sram, uint32_t region) { return rd32(sram + 12 + 8 * region); }
static uint32_t region_length(const uint8_t *sram, uint32_t region) { return rd32(sram + 16 + 8 * region); }
static const uint8_t *region(const uint8_t *sram, uint32_t r) { return sram + region_offset(sram, r); }
static uint32_t kind_of(const uint8_t *sram) { return sram[8]; }
static uint32_t model_of(const uint8_t *sram) { return sram[9]; }
static uint32_t neurons_of(const uint8_t *sram) { return rd16(sram + 10); }
static uint32_t routing_key(const uint8_t *sram) { return rd32(region(sram, REGION_ROUTING)); }

static struct pe_state *pe_state(uint8_t *sram) {
    return (struct pe_state *)(void *)(sram + region_offset(sram, REGION_STATE));
}
static struct neuron_state *neuron_states(uint8_t *sram) {
    return (struct neuron_state *)(void *)(sram + region_offset(sram, REGION_STATE) + S2PE_STATE_BYTES_PER_PE);
}
static uint32_t *program_cursors(uint8_t *sram) { return (uint32_t *)(void *)neuron_states(sram); }
/* A neuron PE with injected currents (a stimulus region) keeps, after its neurons' states, a
 * parameter record per neuron whose bias is the one in force at the tick (MODEL.md §6b), which
 * the model's loop reads instead of the image's; then a cursor per current. */
static int has_currents(const uint8_t *sram) { return region_length(sram, REGION_STIMULUS) != 0; }
static uint8_t *driven_records(uint8_t *sram) { return (uint8_t *)(void *)(neuron_states(sram) + neurons_of(sram)); }

/* MODEL.md §1: results below 2^-126 in magnitude (zeros, subnormals) become +0.0; a NaN becomes
 * the quiet NaN 0x7fc00000, because x86 and Arm generate NaNs of different signs. On the
 * Cortex-M4F the FPU runs in default-NaN mode (set_fpu_mode), where every NaN an operation makes
 * is already 0x7fc00000, and every value flushed is an operation's result: a compare of the
 * magnitude in the FPU is the whole rule. */
#if defined(__ARM_FP)
#define FPSCR_DEFAULT_NAN (1u << 25) /* DN; round to nearest even and flush-to-zero off (FZ 0) */
static void set_fpu_mode(void) { __asm__ volatile("vmsr fpscr, %0" : : "r"(FPSCR_DEFAULT_NAN)); }
static inline __attribute__((always_inline)) float flush(float x) { return __builtin_fabsf(x) < 0x1p-126f ? 0.0f : x; }
#else
static void set_fpu_mode(void) {}
static float flush(float x) {
    uint32_t bits;
    memcpy(&bits, &x, 4);
    uint32_t magnitude = bits & 0x7FFFFFFFu;
    if (magnitude < 0x00800000u) {
        return 0.0f;
    }
    if (magnitude > 0x7F800000u) {
        bits = 0x7FC00000u;
        memcpy(&x, &bits, 4);
    }
    return x;
}
#endif

/* The boot's checks run once per run: compiled for size (GCC's cold), which leaves the tick's
 * code space. */
#define BOOT __attribute__((cold))

/* Integer input sums wrap as two's complement (validation keeps real jobs far from it). */
static int32_t wrapping_add(int32_t a, int32_t b) { return (int32_t)((uint32_t)a + (uint32_t)b); }

/* MODEL.md §6: SplitMix64's finaliser and the counter-based draw. */
static uint64_t mix64(uint64_t z) {
    z = (z ^ (z >> 30)) * 0xBF58476D1CE4E5B9ull;
    z = (z ^ (z >> 27)) * 0x94D049BB133111EBull;
    return z ^ (z >> 31);
}
#define GOLDEN_GAMMA 0x9E3779B97F4A7C15ull
/* A neuron's own stream of draws. */
static uint64_t neuron_stream(uint64_t seed, uint32_t neuron) { return mix64(seed + GOLDEN_GAMMA * ((uint64_t)neuron + 1)); }
static uint32_t poisson_draw(uint64_t seed, uint32_t neuron, uint32_t tick) {
    uint64_t per_neuron = neuron_stream(seed, neuron);
    return (uint32_t)(mix64(per_neuron + GOLDEN_GAMMA * ((uint64_t)tick + 1)) >> 32);
}
/* MODEL.md §6: the counter-based standard normal draw, twelve 16-bit uniforms from three words,
 * less their mean, times 2^-16 (both exact). Inlined into each caller: a call in qubo_neuron's
 * loop costs it 11 instructions an update. */
static inline __attribute__((always_inline)) float normal_draw(uint64_t seed, uint32_t neuron, uint32_t tick) {
    uint64_t per_neuron = neuron_stream(seed, neuron);
    int32_t sum = -393210;
    for (uint32_t k = 0; k < 3; k++) {
        uint64_t word = mix64(per_neuron + GOLDEN_GAMMA * (3 * (uint64_t)tick + k + 1));
        uint32_t low = (uint32_t)word, high = (uint32_t)(word >> 32);
        sum += (int32_t)((low & 0xFFFFu) + (low >> 16) + (high & 0xFFFFu) + (high >> 16));
    }
    return (float)sum * 0x1p-16f;
}

/* `steps` after `tick`, or NEVER past the last tick. */
static uint32_t later(uint32_t tick, uint32_t steps) {
    uint64_t at = (uint64_t)tick + steps;
    return at >= NEVER ? NEVER : (uint32_t)at;
}

/* A "values" field (LAYOUT.md): u8 uniform, u32 count, count items of `item` bytes. */
struct values {
    const uint8_t *items;
    uint32_t stride; /* 0 when uniform */
};
static struct values values_at(const uint8_t *p, uint32_t item) {
    struct values v = { p + 5, p[0] == 1 ? 0 : item };
    return v;
}
static uint32_t values_bytes(const uint8_t *p, uint32_t item) { return 5 + rd32(p + 1) * item; }
static uint32_t value32(struct values v, uint32_t i) { return rd32(v.items + v.stride * i); }
static uint64_t value64(struct values v, uint32_t i) { return rd64(v.items + v.stride * i); }

/* ---- boot: bounds checks, so that no tick or packet reads or writes outside the image ---- */

/* Check a values field at `at` of a region `len` long: uniform holds one item, else one per neuron. */
static BOOT int32_t check_values(const uint8_t *base, uint32_t len, uint32_t *at, uint32_t item, uint32_t n) {
    if (*at > len || len - *at < 5) {
        return S2PE_BAD_PROGRAM;
    }
    uint32_t count = rd32(base + *at + 1);
    if ((base[*at] == 1 && count != 1) || (base[*at] != 1 && count != n)) {
        return S2PE_BAD_PROGRAM;
    }
    if ((uint64_t)count * item > len - *at - 5) {
        return S2PE_BAD_PROGRAM;
    }
    *at += values_bytes(base + *at, item);
    return S2PE_OK;
}

static uint32_t record_bytes(const uint8_t *sram);
static int model_known(uint32_t model);

static BOOT int32_t check_params(const uint8_t *sram, uint32_t n) {
    const uint8_t *p = region(sram, REGION_PARAMS);
    uint32_t len = region_length(sram, REGION_PARAMS);
    if (len < 5) {
        return S2PE_BAD_PARAMS;
    }
    uint32_t count = rd32(p + 1);
    if ((p[0] == 1 && count != 1) || (p[0] != 1 && count != n) || (uint64_t)count * record_bytes(sram) > len - 5) {
        return S2PE_BAD_PARAMS;
    }
    return S2PE_OK;
}

static BOOT int32_t check_list(const uint8_t *sram, const struct table_entry *e, uint32_t n) {
    const uint8_t *rows = region(sram, REGION_ROWS);
    uint32_t len = region_length(sram, REGION_ROWS);
    uint32_t index = (uint32_t)e->a;
    if (e->a < 0 || index > len || e->b > (len - index) / 4) {
        return S2PE_BAD_SYNAPSE_ROW;
    }
    for (uint32_t j = 0; j < e->b; j++) {
        uint32_t row = rd32(rows + index + 4 * j);
        if (row > len || len - row < 2) {
            return S2PE_BAD_SYNAPSE_ROW;
        }
        /* An int8 synapse is 3 bytes (target, weight, delay), an int21 one a word whose low byte
         * is the target. */
        uint32_t count = rd16(rows + row), bytes = e->row == ROW_WIDE_LIST ? 4 : 3;
        if (bytes * count > len - row - 2) {
            return S2PE_BAD_SYNAPSE_ROW;
        }
        for (uint32_t k = 0; k < count; k++) {
            if (rows[row + 2 + bytes * k] >= n) {
                return S2PE_BAD_SYNAPSE_ROW;
            }
        }
    }
    return S2PE_OK;
}

static BOOT int32_t check_table(const uint8_t *sram, uint32_t n) {
    const uint8_t *t = region(sram, REGION_TABLE);
    uint32_t len = region_length(sram, REGION_TABLE);
    if (len < 4 || rd32(t) > (len - 4) / TABLE_ENTRY_BYTES) {
        return S2PE_BAD_TABLE_ENTRY;
    }
    const struct table_entry *entries = (const struct table_entry *)(const void *)(t + 4);
    for (uint32_t k = 0; k < rd32(t); k++) {
        const struct table_entry *e = &entries[k];
        if (e->channel >= CHANNELS || e->row > ROW_WIDE_LIST || (e->row == ROW_RING_SHIFT && e->c == 0)) {
            return S2PE_BAD_TABLE_ENTRY;
        }
        /* Sorted by the source PE's key, which the mask selects: a packet's entries are found
         * by binary search. */
        if (e->mask != KEY_PE_MASK || (e->key & ~KEY_PE_MASK) != 0 || (k > 0 && e->key < entries[k - 1].key)) {
            return S2PE_BAD_TABLE_ENTRY;
        }
        if (e->row == ROW_LIST || e->row == ROW_WIDE_LIST) {
            int32_t status = check_list(sram, e, n);
            if (status != S2PE_OK) {
                return status;
            }
        }
    }
    return S2PE_OK;
}

/* Walks the programs; on success `*programs` is their count and `*per_neuron` that of the
 * periodic and refractory Poisson programs (each keeps a word of state per neuron). */
static BOOT int32_t check_stimulus(const uint8_t *sram, uint32_t n, uint32_t *programs, uint32_t *per_neuron) {
    const uint8_t *s = region(sram, REGION_STIMULUS);
    uint32_t len = region_length(sram, REGION_STIMULUS);
    if (len < 4) {
        return S2PE_BAD_PROGRAM;
    }
    *programs = rd32(s);
    uint32_t at = 4;
    for (uint32_t p = 0; p < *programs; p++) {
        if (at >= len) {
            return S2PE_BAD_PROGRAM;
        }
        uint32_t kind = s[at++];
        if (kind == PROGRAM_STORED) {
            if (len - at < 4 || rd32(s + at) > (len - at - 4) / 4) {
                return S2PE_BAD_PROGRAM;
            }
            at += 4 + 4 * rd32(s + at);
        } else if (kind == PROGRAM_PERIODIC) {
            if (len - at < 4) {
                return S2PE_BAD_PROGRAM;
            }
            uint32_t segments = rd32(s + at);
            at += 4;
            ++*per_neuron;
            for (uint32_t k = 0; k < segments; k++) {
                if (len - at < 8) {
                    return S2PE_BAD_PROGRAM;
                }
                at += 8;
                int32_t status = check_values(s, len, &at, 4, n);
                if (status == S2PE_OK) {
                    status = check_values(s, len, &at, 4, n);
                }
                if (status != S2PE_OK) {
                    return status;
                }
            }
        } else if (kind == PROGRAM_POISSON || kind == PROGRAM_POISSON_REFRACTORY) {
            if (len - at < 20) {
                return S2PE_BAD_PROGRAM;
            }
            at += 20;
            int32_t status = check_values(s, len, &at, 8, n);
            if (status == S2PE_OK && kind == PROGRAM_POISSON_REFRACTORY) {
                status = check_values(s, len, &at, 4, n);
                ++*per_neuron;
            }
            if (status != S2PE_OK) {
                return status;
            }
        } else {
            return S2PE_BAD_PROGRAM;
        }
    }
    return S2PE_OK;
}

/* A neuron PE's currents: every target a neuron of the PE, every list inside the region, every
 * noise interval at least 1. `*currents`: their count. */
static BOOT int32_t check_currents(const uint8_t *sram, uint32_t n, uint32_t *currents) {
    const uint8_t *s = region(sram, REGION_STIMULUS);
    uint32_t len = region_length(sram, REGION_STIMULUS);
    if (len == 0) {
        return S2PE_OK;
    }
    if (len < 4) {
        return S2PE_BAD_CURRENT;
    }
    *currents = rd32(s);
    uint32_t at = 4;
    for (uint32_t k = 0; k < *currents; k++) {
        if (len - at < 3) {
            return S2PE_BAD_CURRENT;
        }
        uint32_t kind = s[at], targets = rd16(s + at + 1);
        at += 3;
        if (targets > len - at) {
            return S2PE_BAD_CURRENT;
        }
        for (uint32_t t = 0; t < targets; t++) {
            if (s[at + t] >= n) {
                return S2PE_BAD_CURRENT;
            }
        }
        at += targets;
        uint32_t values = kind == CURRENT_SINE ? SINE_BYTES : kind == CURRENT_NOISE ? NOISE_BYTES : 4;
        if (kind > CURRENT_NOISE || len - at < values) {
            return S2PE_BAD_CURRENT;
        }
        if (kind == CURRENT_STEPS) {
            if (rd32(s + at) > (len - at - 4) / 8) {
                return S2PE_BAD_CURRENT;
            }
            values += 8 * rd32(s + at);
        }
        if (kind == CURRENT_NOISE && rd32(s + at + 16) == 0) {
            return S2PE_BAD_CURRENT;
        }
        at += values;
    }
    return S2PE_OK;
}

static BOOT int32_t check_recording(const uint8_t *sram, uint32_t n) {
    const uint8_t *r = region(sram, REGION_RECORDING);
    uint32_t len = region_length(sram, REGION_RECORDING);
    if (len < RECORDING_FIXED_BYTES) {
        return S2PE_BAD_RECORDING;
    }
    uint32_t recorded = rd16(r + 25);
    if (recorded > len - RECORDING_FIXED_BYTES || (kind_of(sram) == KIND_SOURCES && recorded > 0)) {
        return S2PE_BAD_RECORDING;
    }
    for (uint32_t k = 0; k < recorded; k++) {
        if (r[RECORDING_FIXED_BYTES + k] >= n) {
            return S2PE_BAD_RECORDING;
        }
    }
    return S2PE_OK;
}

BOOT int32_t s2pe_boot(uint8_t *sram, uint32_t sram_bytes) {
    if (sram_bytes < HEADER_BYTES) {
        return S2PE_REGION_OUTSIDE_SRAM;
    }
    if (rd32(sram) != S2PE_IMAGE_MAGIC) {
        return S2PE_BAD_MAGIC;
    }
    if (rd16(sram + 4) != S2PE_IMAGE_VERSION) {
        return S2PE_BAD_VERSION;
    }
    set_fpu_mode();
    uint32_t kind = kind_of(sram), model = model_of(sram), n = neurons_of(sram);
    if (!((kind == KIND_NEURONS && model_known(model)) || (kind == KIND_SOURCES && model == MODEL_SPIKE_SOURCE))) {
        return S2PE_BAD_KIND;
    }
    if (n > MAX_NEURONS) {
        return S2PE_TOO_MANY_NEURONS;
    }
    /* In header order and disjoint: the program writes only the state region, so no check below
     * can be undone by a later write. */
    uint64_t previous_end = HEADER_BYTES;
    for (uint32_t r = 1; r < REGIONS; r++) {
        uint64_t end = (uint64_t)region_offset(sram, r) + region_length(sram, r);
        if (region_offset(sram, r) % 4 != 0 || end > sram_bytes) {
            return S2PE_REGION_OUTSIDE_SRAM;
        }
        if (region_offset(sram, r) < previous_end) {
            return S2PE_REGIONS_OVERLAP;
        }
        previous_end = end;
    }
    if (region_length(sram, REGION_TIMER) < 4 || region_length(sram, REGION_ROUTING) < 4) {
        return S2PE_REGION_TRUNCATED;
    }
    int32_t status;
    uint32_t programs = 0, per_neuron = 0, currents = 0;
    if (kind == KIND_NEURONS) {
        status = check_params(sram, n);
        if (status == S2PE_OK) {
            status = check_table(sram, n);
        }
        if (status == S2PE_OK) {
            status = check_currents(sram, n, &currents);
        }
    } else {
        status = check_stimulus(sram, n, &programs, &per_neuron);
    }
    if (status == S2PE_OK) {
        status = check_recording(sram, n);
    }
    if (status != S2PE_OK) {
        return status;
    }
    int driven = kind == KIND_NEURONS && has_currents(sram);
    uint64_t copies = driven ? (uint64_t)n * record_bytes(sram) + (uint64_t)currents * S2PE_STATE_BYTES_PER_CURRENT : 0;
    uint64_t state_bytes = S2PE_STATE_BYTES_PER_PE +
        (kind == KIND_NEURONS ? (uint64_t)n * S2PE_STATE_BYTES_PER_NEURON + copies
                              : ((uint64_t)programs + (uint64_t)per_neuron * n) * S2PE_STATE_BYTES_PER_PROGRAM);
    if (region_length(sram, REGION_STATE) < state_bytes) {
        return S2PE_STATE_TOO_SMALL;
    }

    /* MODEL.md §3: V = v_init, traces +0.0, counters and rings 0. */
    memset(sram + region_offset(sram, REGION_STATE), 0, (size_t)state_bytes);
    struct pe_state *st = pe_state(sram);
    st->silenced_from = NEVER;
    st->last_source = NEVER; /* no source key: those have their low byte clear */
    if (kind == KIND_NEURONS) {
        const uint8_t *params = region(sram, REGION_PARAMS);
        uint32_t stride = params[0] == 1 ? 0 : record_bytes(sram);
        struct neuron_state *ns = neuron_states(sram);
        for (uint32_t i = 0; i < n; i++) {
            const uint8_t *record = params + 5 + stride * i;
            ns[i].v = rdf(record + 16);
            /* izhikevich's u starts at b * v_init (MODEL.md §3); every other second variable at +0. */
            if (model == MODEL_IZHIKEVICH) {
                ns[i].second = flush(rdf(record + 44) * ns[i].v);
            }
            if (driven) {
                memcpy(driven_records(sram) + record_bytes(sram) * i, record, record_bytes(sram));
            }
        }
    }
    return S2PE_OK;
}

/* ---- the tick ---- */

static void fire(struct pe_state *st, uint32_t neuron) { st->fired_bits[neuron / 32] |= 1u << (neuron % 32); }
/* Neurons 0 .. n - 1 all fire. */
static void fire_all(struct pe_state *st, uint32_t n) {
    for (uint32_t w = 0; w < n / 32; w++) {
        st->fired_bits[w] = ~0u;
    }
    if (n % 32 != 0) {
        st->fired_bits[n / 32] |= (1u << (n % 32)) - 1;
    }
}

/* One neuron's parameters (LAYOUT.md's record: the membrane's 40 bytes, then the model's). */
struct params {
    float theta, beta, bias, v_reset;
    uint32_t refractory;
    float alpha[CHANNELS];
    uint32_t subtract;
    float alpha_adapt, adapt_increment; /* alif */
    float a, b, c, d;                   /* izhikevich */
    uint64_t seed, fire_threshold;      /* lif_prob, qubo_neuron: its population's seed; lif_prob: its draw's threshold */
    uint32_t first;                     /* lif_prob, qubo_neuron: the population index of the PE's neuron 0 */
    float e_exc, e_inh, g_unit_exc, g_unit_inh; /* lif_cond */
    float rise_exc, rise_inh;                   /* lif_alpha */
};
static inline __attribute__((always_inline)) struct params params_at(const uint8_t *record, uint32_t model) {
    /* Only the membrane's fields and the model's own are set: the model reads no other (and
     * zeroing them would be stores in every neuron's update). */
    struct params p;
    p.theta = rdf(record), p.beta = rdf(record + 4), p.bias = rdf(record + 8), p.v_reset = rdf(record + 12);
    p.refractory = rd32(record + 20);
    p.alpha[0] = rdf(record + 24), p.alpha[1] = rdf(record + 28), p.alpha[2] = rdf(record + 32);
    p.subtract = rd32(record + 36) & RESET_SUBTRACTS;
    if (model == MODEL_ALIF) {
        p.alpha_adapt = rdf(record + 40);
        p.adapt_increment = rdf(record + 44);
    }
    if (model == MODEL_LIF_PROB || model == MODEL_QUBO_NEURON) {
        p.seed = rd64(record + 40);
        p.first = rd32(record + 48);
    }
    if (model == MODEL_LIF_PROB) {
        p.fire_threshold = rd64(record + 52);
    }
    if (model == MODEL_LIF_COND) {
        p.e_exc = rdf(record + 40);
        p.e_inh = rdf(record + 44);
        p.g_unit_exc = rdf(record + 48);
        p.g_unit_inh = rdf(record + 52);
    }
    if (model == MODEL_LIF_ALPHA) {
        p.rise_exc = rdf(record + 40);
        p.rise_inh = rdf(record + 44);
    }
    if (model == MODEL_IZHIKEVICH) {
        p.a = rdf(record + 40);
        p.b = rdf(record + 44);
        p.c = rdf(record + 48);
        p.d = rdf(record + 52);
    }
    return p;
}

/* MODEL.md §4, steps 1-2, for one trace: take its ring slot's input, decay, then add. */
static inline __attribute__((always_inline)) void deliver_into(float *trace, float alpha, int32_t *ring_slot) {
    int32_t input = *ring_slot;
    *ring_slot = 0;
    *trace = flush(alpha * *trace + (float)input);
}
/* The same for channel c's trace and slot. */
static inline __attribute__((always_inline)) void deliver(struct neuron_state *neuron, float alpha, uint32_t c,
                                                          uint32_t slot) {
    deliver_into(&neuron->trace[c], alpha, &neuron->ring[c][slot]);
}

/* MODEL.md §4, steps 1-2: the channels of `model` delivered and decayed. A channel the model
 * lacks (lif, alif: gain; lif_gain: inh) has no projections and is not computed. */
static inline __attribute__((always_inline)) void deliver_all(const struct params *p, struct neuron_state *neuron,
                                                              uint32_t model, uint32_t slot) {
    deliver(neuron, p->alpha[0], 0, slot);
    if (model != MODEL_LIF_GAIN) {
        deliver(neuron, p->alpha[1], 1, slot);
    }
    if (model == MODEL_LIF_GAIN || model == MODEL_LIF_GATED) {
        deliver(neuron, p->alpha[2], 2, slot);
    }
}

/* MODEL.md §4, steps 1-3: the channels of `model` delivered and decayed, then its drive. */
static inline __attribute__((always_inline)) float drive_of(const struct params *p, struct neuron_state *neuron,
                                                            uint32_t model, uint32_t slot) {
    deliver_all(p, neuron, model, slot);
    float exc = neuron->trace[0], inh = neuron->trace[1], gain = neuron->trace[2];
    return flush(model == MODEL_LIF_GAIN ? exc * gain : model == MODEL_LIF_GATED ? exc * gain - inh : exc - inh);
}

/* MODEL.md §4, steps 4-6, against the threshold in force: refractory hold, membrane, threshold
 * and reset; with `draws` (lif_prob), a neuron at its threshold spikes only if its draw for
 * (its population index `index`, `tick`) says so. Returns whether the neuron spiked. */
static inline __attribute__((always_inline)) int membrane_step(const struct params *p, struct neuron_state *neuron,
                                                               float drive, float threshold, int draws, uint32_t index,
                                                               uint32_t tick) {
    if (neuron->refractory_left > 0) {
        neuron->refractory_left--;
        return 0;
    }
    float updated = flush((p->beta * neuron->v + drive) + p->bias);
    if (updated >= threshold && (!draws || (uint64_t)poisson_draw(p->seed, index, tick) < p->fire_threshold)) {
        neuron->v = p->subtract ? flush(updated - threshold) : p->v_reset;
        neuron->refractory_left = p->refractory;
        return 1;
    }
    neuron->v = updated;
    return 0;
}

/* lif, lif_gain, lif_gated (MODEL.md §4). */
static inline __attribute__((always_inline)) int update_lif(const struct params *p, struct neuron_state *neuron,
                                                            uint32_t model, uint32_t slot) {
    return membrane_step(p, neuron, drive_of(p, neuron, model, slot), p->theta, 0, 0, 0);
}

/* lif_cond (MODEL.md §2): each trace times its unit a conductance pulling V toward its reversal
 * potential, the drive from V before the update; then lif's steps. */
static inline __attribute__((always_inline)) int update_lif_cond(const struct params *p, struct neuron_state *neuron,
                                                                 uint32_t slot) {
    deliver_all(p, neuron, MODEL_LIF_COND, slot);
    float v = neuron->v;
    float drive = flush((p->g_unit_exc * neuron->trace[0]) * (p->e_exc - v) +
                        (p->g_unit_inh * neuron->trace[1]) * (p->e_inh - v));
    return membrane_step(p, neuron, drive, p->theta, 0, 0, 0);
}

/* lif_alpha (MODEL.md §2): each channel's current rises from its rise, then the rise takes the
 * tick's input; the drive is each current plus its weighted rise; then lif's steps. The rises
 * live in the state's unused slots: exc in the gain trace, inh in the second variable. */
static inline __attribute__((always_inline)) void alpha_channel(float alpha, float *current, float *rise,
                                                                int32_t *ring_slot) {
    *current = flush(alpha * *current + alpha * *rise);
    deliver_into(rise, alpha, ring_slot);
}
static inline __attribute__((always_inline)) int update_lif_alpha(const struct params *p, struct neuron_state *neuron,
                                                                  uint32_t slot) {
    alpha_channel(p->alpha[0], &neuron->trace[0], &neuron->trace[2], &neuron->ring[0][slot]);
    alpha_channel(p->alpha[1], &neuron->trace[1], &neuron->second, &neuron->ring[1][slot]);
    float drive = flush((neuron->trace[0] + p->rise_exc * neuron->trace[2]) -
                        (neuron->trace[1] + p->rise_inh * neuron->second));
    return membrane_step(p, neuron, drive, p->theta, 0, 0, 0);
}

/* alif (MODEL.md §2): the adaptation decays, the threshold in force is theta + a, and a spike
 * raises a by the increment. */
static inline __attribute__((always_inline)) int update_alif(const struct params *p, struct neuron_state *neuron,
                                                             uint32_t slot) {
    float drive = drive_of(p, neuron, MODEL_ALIF, slot);
    float decayed = flush(p->alpha_adapt * neuron->second);
    int spiked = membrane_step(p, neuron, drive, p->theta + decayed, 0, 0, 0);
    neuron->second = spiked ? flush(decayed + p->adapt_increment) : decayed;
    return spiked;
}

/* lif_prob (MODEL.md §2): lif whose spikes at its threshold are drawn, local neuron `i`. */
static inline __attribute__((always_inline)) int update_lif_prob(const struct params *p, struct neuron_state *neuron,
                                                                 uint32_t slot, uint32_t i,
                                                                 uint32_t tick) {
    float drive = drive_of(p, neuron, MODEL_LIF_PROB, slot);
    return membrane_step(p, neuron, drive, p->theta, 1, p->first + i, tick);
}

/* qubo_neuron (MODEL.md §2): V' = ((beta V - 0.1 S) - 0.15 V (V V - 1)) + noise, the noise
 * 0.1 theta + theta z from the neuron's normal draw; a spike at V' >= theta resets by `reset`. */
static inline __attribute__((always_inline)) int update_qubo(const struct params *p, struct neuron_state *neuron,
                                                             uint32_t slot, uint32_t i,
                                                             uint32_t tick) {
    float drive = drive_of(p, neuron, MODEL_QUBO_NEURON, slot);
    float v = neuron->v;
    float noise = 0.1f * p->theta + p->theta * normal_draw(p->seed, p->first + i, tick);
    float updated = flush(((p->beta * v - 0.1f * drive) - (0.15f * v) * (v * v - 1.0f)) + noise);
    if (updated >= p->theta) {
        neuron->v = p->subtract ? flush(updated - p->theta) : p->v_reset;
        return 1;
    }
    neuron->v = updated;
    return 0;
}

/* izhikevich (MODEL.md §2): I = S + bias; two half steps of 0.5 ms with the step's first u;
 * then u; a spike at v >= 30 sets v = c and raises u by d. */
static inline __attribute__((always_inline)) int update_izhikevich(const struct params *p, struct neuron_state *neuron,
                                                                   uint32_t slot) {
    float input = drive_of(p, neuron, MODEL_IZHIKEVICH, slot) + p->bias;
    float v = neuron->v, u = neuron->second;
    for (int half = 0; half < 2; half++) {
        float quadratic = ((0.04f * v) * v + 5.0f * v) + 140.0f;
        v = flush(v + 0.5f * ((quadratic - u) + input));
    }
    u = flush(u + p->a * (p->b * v - u));
    if (v >= 30.0f) {
        neuron->v = p->c;
        neuron->second = flush(u + p->d);
        return 1;
    }
    neuron->v = v;
    neuron->second = u;
    return 0;
}

/* Every neuron of the PE by `model`, neuron i's parameters at `params` + `stride` * i (0: one
 * record for all); `hoist`: the one record read once into a local (the compiler cannot hoist
 * loads from SRAM that the loop also writes). Always inlined with constants, so each model
 * gets a loop of its own. */
static inline __attribute__((always_inline)) void update_model(uint8_t *sram, struct pe_state *st, uint32_t slot,
                                                               const uint8_t *params, uint32_t model,
                                                               uint32_t stride, int hoist) {
    uint32_t n = neurons_of(sram);
    struct neuron_state *ns = neuron_states(sram);
    struct params shared = { 0 };
    if (hoist) {
        shared = params_at(params, model);
    }
    uint32_t tick = st->tick;
    for (uint32_t i = 0; i < n; i++) {
        struct params own;
        if (!hoist) {
            own = params_at(params + stride * i, model);
        }
        const struct params *p = hoist ? &shared : &own;
        int spiked = model == MODEL_ALIF         ? update_alif(p, &ns[i], slot)
                     : model == MODEL_IZHIKEVICH ? update_izhikevich(p, &ns[i], slot)
                     : model == MODEL_LIF_PROB   ? update_lif_prob(p, &ns[i], slot, i, tick)
                     : model == MODEL_QUBO_NEURON ? update_qubo(p, &ns[i], slot, i, tick)
                     : model == MODEL_LIF_COND   ? update_lif_cond(p, &ns[i], slot)
                     : model == MODEL_LIF_ALPHA  ? update_lif_alpha(p, &ns[i], slot)
                                                 : update_lif(p, &ns[i], model, slot);
        if (spiked) {
            fire(st, i);
        }
    }
}

/* The loop of each model over the records at `params`: the lif family's twice, its common
 * uniform case reading its record once; the others' once, a uniform record read per neuron
 * (code space: the program has 12 KiB). */
#define MODEL_LOOP(name, model, bytes)                                                                           \
    static void name(uint8_t *sram, struct pe_state *st, uint32_t slot, const uint8_t *params, int uniform) {    \
        uniform ? update_model(sram, st, slot, params, model, 0, 1)                                              \
                : update_model(sram, st, slot, params, model, bytes, 0);                                         \
    }
#define MODEL_LOOP_ONCE(name, model, bytes)                                                                      \
    static void name(uint8_t *sram, struct pe_state *st, uint32_t slot, const uint8_t *params, int uniform) {    \
        update_model(sram, st, slot, params, model, uniform ? 0 : bytes, 0);                                     \
    }
MODEL_LOOP(run_lif, MODEL_LIF, MEMBRANE_RECORD_BYTES)
MODEL_LOOP(run_lif_gain, MODEL_LIF_GAIN, MEMBRANE_RECORD_BYTES)
MODEL_LOOP(run_lif_gated, MODEL_LIF_GATED, MEMBRANE_RECORD_BYTES)
MODEL_LOOP_ONCE(run_alif, MODEL_ALIF, ALIF_RECORD_BYTES)
MODEL_LOOP_ONCE(run_izhikevich, MODEL_IZHIKEVICH, IZHIKEVICH_RECORD_BYTES)
MODEL_LOOP_ONCE(run_lif_prob, MODEL_LIF_PROB, LIF_PROB_RECORD_BYTES)
MODEL_LOOP_ONCE(run_qubo_neuron, MODEL_QUBO_NEURON, QUBO_NEURON_RECORD_BYTES)
MODEL_LOOP_ONCE(run_lif_cond, MODEL_LIF_COND, LIF_COND_RECORD_BYTES)
MODEL_LOOP_ONCE(run_lif_alpha, MODEL_LIF_ALPHA, LIF_ALPHA_RECORD_BYTES)

/* The model table: by the header's model code (proto's ModelDefinition::code), the bytes of a
 * parameter record and the tick's loop; a model with no loop has no neurons. */
static const struct model_entry {
    uint32_t record_bytes;
    void (*run)(uint8_t *sram, struct pe_state *st, uint32_t slot, const uint8_t *params, int uniform);
} model_table[MODELS] = {
    [MODEL_LIF] = { MEMBRANE_RECORD_BYTES, run_lif },
    [MODEL_LIF_GAIN] = { MEMBRANE_RECORD_BYTES, run_lif_gain },
    [MODEL_LIF_GATED] = { MEMBRANE_RECORD_BYTES, run_lif_gated },
    [MODEL_SPIKE_SOURCE] = { 0, 0 },
    [MODEL_ALIF] = { ALIF_RECORD_BYTES, run_alif },
    [MODEL_IZHIKEVICH] = { IZHIKEVICH_RECORD_BYTES, run_izhikevich },
    [MODEL_LIF_PROB] = { LIF_PROB_RECORD_BYTES, run_lif_prob },
    [MODEL_QUBO_NEURON] = { QUBO_NEURON_RECORD_BYTES, run_qubo_neuron },
    [MODEL_LIF_COND] = { LIF_COND_RECORD_BYTES, run_lif_cond },
    [MODEL_LIF_ALPHA] = { LIF_ALPHA_RECORD_BYTES, run_lif_alpha },
};

static int model_known(uint32_t model) { return model < MODELS && model_table[model].run != 0; }
static uint32_t record_bytes(const uint8_t *sram) { return model_table[model_of(sram)].record_bytes; }

/* sin(2 pi turns / 2^32) by MODEL.md §6b: the quarter by the top bits, the fraction of the
 * quarter exactly in integers, one binary32 polynomial. */
static float sine_turns(uint32_t turns) {
    uint32_t quarter = turns >> 30, within = turns & 0x3FFFFFFFu;
    uint32_t from_peak = quarter & 1 ? 0x40000000u - within : within;
    float y = (float)from_peak * 0x1p-30f, z = y * y;
    float s = y * (0x1.921fb4p+0f + z * (-0x1.4abbb6p-1f + z * (0x1.4667a8p-4f + z * (-0x1.32382ep-8f + z * 0x1.3c989cp-13f))));
    return quarter >= 2 ? -s : s;
}

/* MODEL.md §6b: each neuron's bias in force at `tick` in its driven record, the sum of its
 * currents (the currents in image order) added to the image's bias. A current off at a tick
 * adds +0, which leaves a flushed sum as it is, so it is skipped. */
static void inject_currents(uint8_t *sram, uint32_t tick) {
    const uint8_t *s = region(sram, REGION_STIMULUS), *params = region(sram, REGION_PARAMS);
    uint32_t n = neurons_of(sram), count = rd32(s), bytes = record_bytes(sram);
    uint32_t stride = params[0] == 1 ? 0 : bytes;
    uint8_t *records = driven_records(sram);
    uint32_t *cursors = (uint32_t *)(void *)(records + n * bytes);
    /* The sums, in the records' bias fields until the last loop. */
#define SUM(i) (*(float *)(void *)(records + bytes * (i) + 8))
    for (uint32_t i = 0; i < n; i++) {
        SUM(i) = 0.0f;
    }
    const uint8_t *at = s + 4;
    for (uint32_t k = 0; k < count; k++) {
        uint32_t kind = at[0], targets = rd16(at + 1);
        const uint8_t *to = at + 3, *v = to + targets;
        float value;
        if (kind == CURRENT_STEPS) {
            uint32_t changes = rd32(v);
            at = v + 4 + 8 * changes;
            while (cursors[k] < changes && rd32(v + 4 + 8 * cursors[k]) <= tick) {
                cursors[k]++;
            }
            if (cursors[k] == 0) {
                continue;
            }
            value = rdf(v + 8 * cursors[k]);
        } else {
            uint32_t start = rd32(v + (kind == CURRENT_SINE ? 16 : 20)), stop = rd32(v + (kind == CURRENT_SINE ? 20 : 24));
            at = v + (kind == CURRENT_SINE ? SINE_BYTES : NOISE_BYTES);
            if (tick < start || tick >= stop) {
                continue;
            }
            if (kind == CURRENT_NOISE) {
                uint32_t draw = (tick - start) / rd32(v + 16), first = rd32(v + 28);
                for (uint32_t t = 0; t < targets; t++) {
                    float noise = flush(rdf(v) + rdf(v + 4) * normal_draw(rd64(v + 8), first + to[t], draw));
                    SUM(to[t]) = flush(SUM(to[t]) + noise);
                }
                continue;
            }
            value = flush(rdf(v + 4) + rdf(v) * sine_turns(rd32(v + 12) + rd32(v + 8) * (tick - start)));
        }
        for (uint32_t t = 0; t < targets; t++) {
            SUM(to[t]) = flush(SUM(to[t]) + value);
        }
    }
    for (uint32_t i = 0; i < n; i++) {
        SUM(i) = flush(rdf(params + 5 + stride * i + 8) + SUM(i));
    }
#undef SUM
}

/* The tick's all-to-all input, one counter per channel for every neuron, is added to each
 * neuron's slot before the update, and only in a tick that has some: the update then takes its
 * input from the ring alone, and most ticks of most PEs have none. */
static void update_neurons(uint8_t *sram, struct pe_state *st, uint32_t slot) {
    struct neuron_state *ns = neuron_states(sram);
    uint32_t n = neurons_of(sram);
    for (uint32_t c = 0; c < CHANNELS; c++) {
        int32_t all = st->broadcast[c][slot];
        if (all != 0) {
            for (uint32_t i = 0; i < n; i++) {
                ns[i].ring[c][slot] = wrapping_add(ns[i].ring[c][slot], all);
            }
            st->broadcast[c][slot] = 0;
        }
    }
    const uint8_t *params = region(sram, REGION_PARAMS);
    if (has_currents(sram)) {
        inject_currents(sram, st->tick);
        model_table[model_of(sram)].run(sram, st, slot, driven_records(sram), 0);
    } else {
        model_table[model_of(sram)].run(sram, st, slot, params + 5, params[0] == 1);
    }
}

static void run_programs(uint8_t *sram, struct pe_state *st, uint32_t tick) {
    const uint8_t *s = region(sram, REGION_STIMULUS);
    uint32_t programs = rd32(s), n = neurons_of(sram);
    uint32_t *cursors = program_cursors(sram);
    /* After the cursors, the per-neuron words of the periodic and refractory Poisson programs. */
    uint32_t *ready = cursors + programs;
    const uint8_t *at = s + 4;
    for (uint32_t p = 0; p < programs; p++) {
        uint32_t kind = *at++;
        if (kind == PROGRAM_STORED) {
            uint32_t count = rd32(at);
            const uint8_t *spikes = at + 4;
            for (; cursors[p] < count; cursors[p]++) {
                uint32_t packed = rd32(spikes + 4 * cursors[p]);
                if (packed >> 8 > tick) {
                    break;
                }
                if (packed >> 8 == tick && (packed & 0xFF) < n) {
                    fire(st, packed & 0xFF);
                }
            }
            at = spikes + 4 * count;
        } else if (kind == PROGRAM_PERIODIC) {
            uint32_t segments = rd32(at);
            at += 4;
            /* Per neuron, the next tick it fires in the segment in force (MODEL.md §6's periodic
             * rule, counted forward from the segment's first tick: no division per tick). */
            uint32_t *next = ready;
            ready += n;
            for (uint32_t k = 0; k < segments; k++) {
                uint32_t from = rd32(at), to = rd32(at + 4);
                struct values isi = values_at(at + 8, 4);
                const uint8_t *phase_at = at + 8 + values_bytes(at + 8, 4);
                struct values phase = values_at(phase_at, 4);
                at = phase_at + values_bytes(phase_at, 4);
                if (tick < from || tick >= to) {
                    continue;
                }
                if (isi.stride == 0 && phase.stride == 0) {
                    /* One interval and phase for all: every source fires on the same ticks, so
                     * neuron 0's word is the segment's next tick, and a firing tick sets every bit. */
                    if (tick == from) {
                        next[0] = value32(isi, 0) == 0 ? NEVER : later(from, value32(phase, 0));
                    }
                    if (next[0] == tick) {
                        fire_all(st, n);
                        next[0] = later(tick, value32(isi, 0));
                    }
                    continue;
                }
                if (tick == from) {
                    for (uint32_t i = 0; i < n; i++) {
                        next[i] = value32(isi, i) == 0 ? NEVER : later(from, value32(phase, i));
                    }
                }
                for (uint32_t i = 0; i < n; i++) {
                    if (next[i] == tick) {
                        fire(st, i);
                        next[i] = later(tick, value32(isi, i));
                    }
                }
            }
        } else {
            uint64_t seed = rd64(at);
            uint32_t start = rd32(at + 8), stop = rd32(at + 12), first = rd32(at + 16);
            struct values thresholds = values_at(at + 20, 8);
            at += 20 + values_bytes(at + 20, 8);
            int dead = kind == PROGRAM_POISSON_REFRACTORY;
            struct values refractory = { 0, 0 };
            uint32_t *own = ready;
            if (dead) {
                refractory = values_at(at, 4);
                at += values_bytes(at, 4);
                ready += n;
            }
            if (tick < start || tick >= stop) {
                continue;
            }
            for (uint32_t i = 0; i < n; i++) {
                /* MODEL.md §6: a dead time lets a neuron fire from tick `own[i]` on (0: no spike yet). */
                if (dead && tick < own[i]) {
                    continue;
                }
                if ((uint64_t)poisson_draw(seed, first + i, tick) < value64(thresholds, i)) {
                    fire(st, i);
                    if (dead) {
                        own[i] = later(tick + 1, value32(refractory, i));
                    }
                }
            }
        }
    }
}

/* Send the tick's spikes in neuron order and count them; returns how many. */
static uint32_t send_spikes(uint8_t *sram, struct pe_state *st) {
    uint32_t key = routing_key(sram), words = (neurons_of(sram) + 31) / 32, sent = 0;
    for (uint32_t w = 0; w < words; w++) {
        for (uint32_t bits = st->fired_bits[w]; bits != 0; bits &= bits - 1) {
            hal_send_spike(key | (32 * w + (uint32_t)__builtin_ctz(bits)));
            sent++;
        }
    }
    uint32_t low = st->fired_low + sent;
    st->fired_high += low < st->fired_low;
    st->fired_low = low;
    return sent;
}

/* LAYOUT.md, recording: the spike bitfield (or, unrecorded, the count so far) and the voltages;
 * the live stream has the bitfield of a tick with `sent` spikes only (it carries spikes, and a
 * quiet PE has none). */
static void record(uint8_t *sram, struct pe_state *st, uint32_t tick, uint32_t sent) {
    const uint8_t *r = region(sram, REGION_RECORDING);
    uint32_t words = (neurons_of(sram) + 31) / 32;
    if (r[0] != 0) {
        hal_dram_write(rd64(r + 1) + (uint64_t)tick * 4 * words, st->fired_bits, 4 * words);
        if (sent != 0) {
            hal_live_spikes(routing_key(sram), st->fired_bits, words);
        }
    } else {
        uint32_t count[2] = { st->fired_low, st->fired_high };
        hal_dram_write(rd64(r + 17), count, sizeof count);
    }
    uint32_t recorded = rd16(r + 25);
    if (recorded == 0) {
        return;
    }
    const struct neuron_state *ns = neuron_states(sram);
    uint64_t address = rd64(r + 9) + (uint64_t)tick * 4 * recorded;
    float chunk[32];
    for (uint32_t done = 0; done < recorded;) {
        uint32_t take = recorded - done < 32 ? recorded - done : 32;
        for (uint32_t k = 0; k < take; k++) {
            chunk[k] = ns[r[RECORDING_FIXED_BYTES + done + k]].v;
        }
        hal_dram_write(address + 4 * (uint64_t)done, chunk, 4 * take);
        done += take;
    }
}

/* A PE's spike bits set to `from`'s, or cleared (null): eight words in straight stores, which the
 * compiler keeps inline (a loop or memset of them is a call to the C library's). */
_Static_assert(MAX_NEURONS / 32 == 8, "eight words of spike bits");
static inline __attribute__((always_inline)) void set_bits(uint32_t *bits, const uint32_t *from) {
    uint32_t w0 = from ? from[0] : 0, w1 = from ? from[1] : 0, w2 = from ? from[2] : 0, w3 = from ? from[3] : 0;
    uint32_t w4 = from ? from[4] : 0, w5 = from ? from[5] : 0, w6 = from ? from[6] : 0, w7 = from ? from[7] : 0;
    bits[0] = w0, bits[1] = w1, bits[2] = w2, bits[3] = w3, bits[4] = w4, bits[5] = w5, bits[6] = w6, bits[7] = w7;
}

void s2pe_tick(uint8_t *sram) {
    set_fpu_mode();
    struct pe_state *st = pe_state(sram);
    uint32_t tick = st->tick;
    if (kind_of(sram) == KIND_NEURONS) {
        set_bits(st->fired_bits, 0);
        update_neurons(sram, st, tick % SLOTS);
    } else {
        /* Injections fire even when the programs are silenced. */
        set_bits(st->fired_bits, st->injected_bits);
        set_bits(st->injected_bits, 0);
        if (tick < st->silenced_from) {
            run_programs(sram, st, tick);
        }
    }
    record(sram, st, tick, send_spikes(sram, st));
    st->tick = tick + 1;
}

/* ---- received spikes ---- */

/* Add `weight` to local neuron `target`'s ring slot; a target outside the PE is not for it (a
 * source index less a negative offset wraps to far above any neuron count). */
static inline __attribute__((always_inline)) void add_input(struct neuron_state *ns, uint32_t n, uint32_t target,
                                                            uint32_t channel, uint32_t slot, int32_t weight) {
    if (target < n) {
        ns[target].ring[channel][slot] = wrapping_add(ns[target].ring[channel][slot], weight);
    }
}

/* `add_input` for a list's synapse, from neuron 0's ring of the channel; `check_list` saw at
 * boot that every list's target is a neuron of the PE. */
static inline __attribute__((always_inline)) void add_ring(uint8_t *rings, uint32_t target, uint32_t slot,
                                                           int32_t weight) {
    int32_t *ring = (int32_t *)(void *)(rings + S2PE_STATE_BYTES_PER_NEURON * target);
    ring[slot] = wrapping_add(ring[slot], weight);
}

/* A list row, out of line, so that the one-add rows keep their values in registers. */
static __attribute__((noinline)) void apply_list(const uint8_t *sram, struct neuron_state *ns,
                                                 const struct table_entry *e, uint32_t j, uint32_t next) {
    if (j >= e->b) {
        return;
    }
    const uint8_t *rows = region(sram, REGION_ROWS);
    const uint8_t *row = rows + rd32(rows + (uint32_t)e->a + 4 * j);
    /* Neuron 0's ring of the entry's channel, found once; a target's is one neuron state further
     * on per neuron. */
    uint8_t *rings = (uint8_t *)ns[0].ring[e->channel];
    uint32_t synapses = rd16(row);
    if (e->row == ROW_LIST) {
        for (const uint8_t *synapse = row + 2, *end = synapse + 3 * synapses; synapse < end; synapse += 3) {
            add_ring(rings, synapse[0], (next + synapse[2]) % SLOTS, (int8_t)synapse[1]);
        }
    } else { /* ROW_WIDE_LIST: target bits 0-7, delay 8-10, weight 11-31 (LAYOUT.md) */
        for (const uint8_t *synapse = row + 2, *end = synapse + 4 * synapses; synapse < end; synapse += 4) {
            uint32_t word = rd32(synapse);
            add_ring(rings, word & 0xFF, (next + (word >> 8 & 7)) % SLOTS, (int32_t)word >> 11);
        }
    }
}

void s2pe_packet(uint8_t *sram, uint32_t key) {
    if (kind_of(sram) != KIND_NEURONS) {
        return;
    }
    const uint8_t *t = region(sram, REGION_TABLE);
    const struct table_entry *entries = (const struct table_entry *)(const void *)(t + 4), *end = entries + rd32(t);
    uint32_t source = key & KEY_PE_MASK, j = key & 0xFF;
    struct pe_state *st = pe_state(sram);
    const struct table_entry *e = entries + st->last_entry;
    if (source != st->last_source) {
        /* The first entry of the source PE's key: the table is sorted by key. */
        e = entries;
        for (uint32_t span = (uint32_t)(end - e); span > 0;) {
            uint32_t half = span / 2;
            if (e[half].key < source) {
                e += half + 1;
                span -= half + 1;
            } else {
                span = half;
            }
        }
        st->last_source = source;
        st->last_entry = (uint32_t)(e - entries);
    }
    struct neuron_state *ns = neuron_states(sram);
    /* Sent at tick st->tick - 1: a delay d lands in slot (st->tick + d) mod 8 (MODEL.md §4.7). */
    uint32_t next = st->tick, n = neurons_of(sram);
    for (; e < end && e->key == source; e++) {
        if (e->row == ROW_ONE_TO_ONE) {
            add_input(ns, n, j + (uint32_t)e->a, e->channel, (next + e->delay) % SLOTS, e->weight);
        } else if (e->row == ROW_ALL_TO_ALL) {
            uint32_t slot = (next + e->delay) % SLOTS;
            st->broadcast[e->channel][slot] = wrapping_add(st->broadcast[e->channel][slot], e->weight);
            if (e->b == 0) {
                add_input(ns, n, j + (uint32_t)e->a, e->channel, slot, -e->weight);
            }
        } else if (e->row == ROW_RING_SHIFT) {
            uint64_t shifted = (uint64_t)(uint32_t)e->a + j + e->d;
            /* The source and the shift lie below the population size: one subtraction suffices. */
            shifted = shifted < 2 * (uint64_t)e->c ? (shifted >= e->c ? shifted - e->c : shifted) : shifted % e->c;
            if (shifted >= e->b && shifted - e->b < n) {
                add_input(ns, n, (uint32_t)(shifted - e->b), e->channel, (next + e->delay) % SLOTS, e->weight);
            }
        } else {
            apply_list(sram, ns, e, j, next);
        }
    }
}

/* ---- host messages ---- */

void s2pe_inject(uint8_t *sram, uint32_t neuron) {
    if (kind_of(sram) == KIND_SOURCES && neuron < neurons_of(sram)) {
        struct pe_state *st = pe_state(sram);
        st->injected_bits[neuron / 32] |= 1u << (neuron % 32);
    }
}

void s2pe_silence(uint8_t *sram, uint32_t from) {
    struct pe_state *st = pe_state(sram);
    if (from < st->silenced_from) {
        st->silenced_from = from;
    }
}
