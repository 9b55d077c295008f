//! The validator's tests: a small valid job, each test breaking one field of it.

use super::*;
use crate::codec::job_from_json;

/// A small valid job; each test breaks one field of it.
fn base() -> serde_json::Value {
    serde_json::json!({
        "format": 1,
        "network": {
            "populations": [
                {"name": "wta", "size": 4, "model": "lif", "params": {"theta": 1.0, "alpha_exc": 0.9}},
                {"name": "rot", "size": 4, "model": "lif_gain"},
                {"name": "src", "size": 4, "model": "spike_source"}
            ],
            "projections": [
                {"pre": "wta", "post": "wta", "receptor": "inh",
                 "connector": {"all_to_all": {"weight": 5}}},
                {"pre": "src", "post": "rot", "receptor": "gain",
                 "connector": {"list": [{"pre": 0, "post": 1, "weight": 3, "delay": 2}]}}
            ]
        },
        "stimulus": [{"population": "src", "generators": [{"periodic": {"isi": 5}}]}],
        "run": {"steps": 100}
    })
}

fn errors(value: serde_json::Value) -> Vec<String> {
    let job = job_from_json(&value.to_string()).expect("parses");
    match validate(&job, &Limits::default()) {
        Ok(_) => Vec::new(),
        Err(e) => e.errors.iter().map(std::string::ToString::to_string).collect(),
    }
}

fn with(edit: impl FnOnce(&mut serde_json::Value)) -> Vec<String> {
    errors(with_value(edit))
}

#[test]
fn base_job_is_valid() {
    assert_eq!(errors(base()), Vec::<String>::new());
}

#[test]
fn weight_outside_int8_names_the_list_entry() {
    let e = with(|j| j["network"]["projections"][1]["connector"]["list"][0]["weight"] = 300.into());
    assert_eq!(e, ["network.projections[1].connector.list[0].weight: 300 is outside int8 (-128..=127)"]);
}

#[test]
fn structured_weight_and_delay() {
    let e = with(|j| {
        j["network"]["projections"][0]["connector"]["all_to_all"]["weight"] = (-129).into();
        j["network"]["projections"][0]["connector"]["all_to_all"]["delay"] = 8.into();
    });
    assert_eq!(
        e,
        [
            "network.projections[0].connector.all_to_all.weight: -129 is outside int8 (-128..=127)",
            "network.projections[0].connector.all_to_all.delay: delay 8 is larger than 7 (the chip has 8 delay slots)"
        ]
    );
}

#[test]
fn names_are_bounded_and_a_refusal_never_echoes_a_long_one_whole() {
    let long = "n".repeat(MAX_NAME_BYTES + 1);
    assert_eq!(errors(base()), Vec::<String>::new());
    let fits = "é".repeat(MAX_NAME_BYTES / 2);
    assert_eq!(with(|j| j["name"] = fits.clone().into()), Vec::<String>::new());
    let e = with(|j| {
        j["name"] = long.clone().into();
        j["network"]["populations"][2]["name"] = long.clone().into();
    });
    assert_eq!(e[0], "name: the name is 257 bytes long; at most 256");
    assert_eq!(e[1], "network.populations[2].name: the name is 257 bytes long; at most 256");
    // The references to it are unknown, shown cut at the bound.
    assert!(e[2..].iter().all(|e| e.len() < MAX_NAME_BYTES + 100 && e.contains("no population is called")), "{e:?}");
    assert_eq!(e.len(), 4, "{e:?}");
}

#[test]
fn a_name_used_twice_is_one_problem_and_references_keep_the_first() {
    let e = with(|j| {
        let second = serde_json::json!({"name": "wta", "size": 2, "model": "spike_source"});
        j["network"]["populations"].as_array_mut().unwrap().push(second);
    });
    assert_eq!(e, ["network.populations[3].name: population name \"wta\" is used twice"]);
}

#[test]
fn unknown_population() {
    let e = with(|j| j["network"]["projections"][0]["pre"] = "nope".into());
    assert_eq!(e, ["network.projections[0].pre: no population is called \"nope\""]);
    let e = with(|j| j["stimulus"][0]["population"] = "ghost".into());
    assert_eq!(e, ["stimulus[0].population: no population is called \"ghost\""]);
}

#[test]
fn index_out_of_range() {
    let e = with(|j| j["network"]["projections"][1]["connector"]["list"][0]["post"] = 4.into());
    assert_eq!(
        e,
        ["network.projections[1].connector.list[0].post: index 4 is out of range for population \"rot\" of size 4"]
    );
}

#[test]
fn theta_and_decays() {
    let e = with(|j| {
        j["network"]["populations"][0]["params"]["theta"] = 0.0.into();
        j["network"]["populations"][0]["params"]["alpha_exc"] = serde_json::json!([0.5, 1.5, 0.2, -0.1]);
    });
    assert_eq!(
        e,
        [
            "network.populations[0].params.theta: theta must be > 0, got 0",
            "network.populations[0].params.alpha_exc[1]: decay must be in [0, 1], got 1.5",
            "network.populations[0].params.alpha_exc[3]: decay must be in [0, 1], got -0.1"
        ]
    );
}

#[test]
fn a_placement_names_a_population_once_with_1_to_256_neurons_per_pe() {
    assert!(with(|v| v["placement"] = serde_json::json!([{"population": "wta", "max_neurons_per_pe": 2}])).is_empty());
    let e = with(|v| {
        v["placement"] = serde_json::json!([
            {"population": "wta", "max_neurons_per_pe": 0},
            {"population": "ghost", "max_neurons_per_pe": 2},
            {"population": "wta", "max_neurons_per_pe": 257}
        ]);
    });
    assert_eq!(
        e,
        [
            "placement[0].max_neurons_per_pe: 0 neurons per PE: a PE holds 1 to 256",
            "placement[1].population: no population is called \"ghost\"",
            "placement[2].population: population \"wta\" is placed twice",
            "placement[2].max_neurons_per_pe: 257 neurons per PE: a PE holds 1 to 256",
        ]
    );
}

#[test]
fn a_parameter_the_model_does_not_read_is_refused_by_name() {
    let e = with(|j| {
        j["network"]["populations"][0]["params"]["adapt_increment"] = 0.5.into();
        j["network"]["populations"][0]["params"]["alpha_gain"] = 0.5.into();
        j["network"]["populations"][0]["params"]["reset"] = "subtract".into();
        j["network"]["populations"][0]["params"]["beta"] = 1.0.into();
    });
    assert_eq!(e, ["network.populations[0].params.adapt_increment: model lif has no parameter adapt_increment"]);
    let mut j = base();
    j["network"]["populations"][0]["params"]["reset"] = "sideways".into();
    let refused = job_from_json(&j.to_string()).unwrap_err().to_string();
    assert!(refused.contains("unknown variant `sideways`"), "{refused}");
    let e = with(|j| {
        j["network"]["populations"][0]["model"] = "alif".into();
        j["network"]["populations"][0]["params"]["alpha_adapt"] = 1.25.into();
    });
    assert_eq!(e, ["network.populations[0].params.alpha_adapt: decay must be in [0, 1], got 1.25"]);
}

#[test]
fn int21_weights_reach_two_to_the_twenty_and_their_sum_stays_exact() {
    let e = with(|j| {
        j["network"]["projections"][1]["weights"] = "int21".into();
        j["network"]["projections"][1]["connector"]["list"][0]["weight"] = 300.into();
    });
    assert!(e.is_empty(), "{e:?}");
    let e = with(|j| {
        j["network"]["projections"][1]["weights"] = "int21".into();
        j["network"]["projections"][1]["connector"]["list"][0]["weight"] = (1i64 << 20).into();
    });
    assert_eq!(e, ["network.projections[1].connector.list[0].weight: 1048576 is outside int21 (-1048576..=1048575)"]);
    // 2047 int21 inputs a step are exact in an i32, 2048 are not.
    let fan_in = |size: u32| {
        with(|j| {
            j["network"]["populations"][2]["size"] = size.into();
            let projection = serde_json::json!({"pre": "src", "post": "rot", "receptor": "exc", "weights": "int21",
                "connector": {"all_to_all": {"weight": -1048576}}});
            j["network"]["projections"].as_array_mut().unwrap().push(projection);
        })
    };
    let fits = fan_in(2047);
    assert!(fits.is_empty(), "{fits:?}");
    let over = fan_in(2048);
    assert_eq!(over.len(), 1, "{over:?}");
    assert!(over[0].contains("sum to up to 2147483648 in magnitude"), "{over:?}");
}

#[test]
fn per_neuron_array_length() {
    let e = with(|j| j["network"]["populations"][0]["params"]["beta"] = serde_json::json!([0.1, 0.2]));
    assert_eq!(e, ["network.populations[0].params.beta: array has 2 entries but the population has 4 neurons"]);
}

#[test]
fn receptor_must_exist_on_the_model() {
    let e = with(|j| j["network"]["projections"][1]["receptor"] = "inh".into());
    assert_eq!(e, ["network.projections[1].receptor: model lif_gain has no inh channel (it has: exc, gain)"]);
}

#[test]
fn connector_sizes_and_sources() {
    let e = with(|j| {
        j["network"]["populations"][1]["size"] = 3.into();
        j["network"]["projections"][1]["connector"] = serde_json::json!({"one_to_one": {"weight": 1}});
        j["network"]["projections"][0]["post"] = "src".into();
        j["network"]["projections"][0]["receptor"] = "exc".into();
    });
    assert_eq!(
        e,
        [
            "network.projections[0].post: a spike_source has no synapses; use it as pre only",
            "network.projections[1].connector: one_to_one needs equal sizes, but pre has 4 neurons and post has 3"
        ]
    );
}

#[test]
fn stimulus_problems() {
    let e = with(|j| {
        j["stimulus"][0]["generators"] = serde_json::json!([
            {"schedule": [{"from": 10, "to": 20, "isi": 3}, {"from": 15, "to": 12, "isi": [1, 2]}]},
            {"poisson": {"p": 1.5, "seed": 1}},
            {"times": [{"neuron": 9, "steps": [1]}]}
        ]);
    });
    assert_eq!(
        e,
        [
            "stimulus[0].generators[0].schedule[1].to: range is empty or reversed: from 15 to 12",
            "stimulus[0].generators[0].schedule[1].from: segment starts at 15, before the previous segment ends at 20",
            "stimulus[0].generators[0].schedule[1].isi: array has 2 entries but the population has 4 neurons",
            "stimulus[0].generators[1].poisson.p: probability must be in [0, 1], got 1.5",
            "stimulus[0].generators[2].times[0].neuron: index 9 is out of range for population \"src\" of size 4"
        ]
    );
    let e = with(|j| j["stimulus"][0]["population"] = "wta".into());
    assert_eq!(e, ["stimulus[0].population: population \"wta\" is a lif, not a spike_source"]);
}

#[test]
fn a_job_with_thousands_of_problems_keeps_the_first_hundred_and_counts_the_rest() {
    let mut value = base();
    let list: Vec<serde_json::Value> =
        (0..5000).map(|i| serde_json::json!({"pre": 0, "post": 999_999, "weight": 1, "delay": 1 + i % 3})).collect();
    value["network"]["projections"][1]["connector"] = serde_json::json!({"list": list});
    let job = job_from_json(&value.to_string()).unwrap();
    let errors = validate(&job, &Limits::default()).unwrap_err();
    assert_eq!(errors.errors.len(), MAX_PROBLEMS);
    assert_eq!(errors.count(), 5000, "{errors}");
    assert!(errors.to_string().ends_with("… and 4900 more problem(s)"));
    assert!(errors.to_string().len() < 20_000);
}

#[test]
fn size_limits() {
    let job = job_from_json(&base().to_string()).unwrap();
    let tight = Limits { max_neurons: 10, max_steps: 50, max_synapses: 0, ..Limits::default() };
    let e: Vec<String> =
        validate(&job, &tight).unwrap_err().errors.iter().map(std::string::ToString::to_string).collect();
    assert_eq!(
        e,
        [
            "run.steps: steps is 100, over the limit of 50",
            "network.populations: total neurons is 12, over the limit of 10",
            "network.projections: stored synapses is 1, over the limit of 0"
        ]
    );
}

#[test]
fn names_and_format() {
    let e = with(|j| j["network"]["populations"][1]["name"] = "wta".into());
    assert_eq!(e[0], "network.populations[1].name: population name \"wta\" is used twice");
    let mut newer = base();
    newer["format"] = 2.into();
    let parse_error = job_from_json(&newer.to_string()).unwrap_err().to_string();
    assert_eq!(parse_error, "format: 2 is not supported (this build reads format 1)");
    let mut job = job_from_json(&base().to_string()).unwrap();
    job.format = 2;
    let e = validate(&job, &Limits::default()).unwrap_err().to_string();
    assert_eq!(e, "format: format 2 is not supported (this build reads format 1)");
}

#[test]
fn parse_errors_name_the_place() {
    let mut typo = base();
    typo["network"]["populations"][0]["modle"] = "lif".into();
    let e = job_from_json(&typo.to_string()).unwrap_err().to_string();
    assert!(e.contains("unknown field `modle`"), "{e}");
}

#[test]
fn voltages_of_sources_cannot_be_recorded() {
    let e = with(|j| j["network"]["populations"][2]["record"] = serde_json::json!({"voltages": "all"}));
    assert_eq!(e, ["network.populations[2].record.voltages: a spike_source has no membrane voltage to record"]);
}

#[test]
fn currents_are_checked_field_by_field() {
    let ok = with(|v| {
        v["currents"] = serde_json::json!([
            {"population": "wta", "source": {"steps": [{"step": 0, "amplitude": 0.5}, {"step": 10, "amplitude": 0}]}},
            {"population": "rot", "neurons": [1, 3], "source": {"sine": {"amplitude": 0.5, "frequency": 4000}}},
            {"population": "wta", "neurons": [0], "source": {"noise": {"mean": 0.1, "stdev": 0.2, "seed": 3}}}
        ]);
    });
    assert!(ok.is_empty(), "{ok:?}");
    let bad = with(|v| {
        v["currents"] = serde_json::json!([
            {"population": "src", "source": {"steps": []}},
            {"population": "wta", "neurons": [1, 4, 1], "source": {"steps": [{"step": 5, "amplitude": 1}, {"step": 5, "amplitude": 2}]}},
            {"population": "rot", "source": {"noise": {"mean": 0, "stdev": 1, "seed": 3, "interval": 0, "start": 9, "stop": 4}}},
            {"population": "nope", "source": {"steps": []}}
        ]);
    });
    assert_eq!(
        bad,
        [
            r#"currents[0].population: population "src" is a spike_source, which takes no injected current (it has no bias)"#,
            r#"currents[1].neurons[1]: index 4 is out of range for population "wta" of size 4"#,
            "currents[1].neurons[2]: neuron 1 is listed twice",
            "currents[1].source.steps[1].step: step 5 does not come after the step before it, 5",
            "currents[2].source.noise.stop: range is empty or reversed: from 9 to 4",
            "currents[2].source.noise.interval: must be at least 1",
            r#"currents[3].population: no population is called "nope""#,
        ]
    );
}

#[test]
fn what_currents_cost_is_bounded() {
    let job = job_from_json(
        &with_value(|v| {
            v["currents"] = serde_json::json!([
                {"population": "wta", "source": {"steps": [{"step": 0, "amplitude": 0.5}, {"step": 1, "amplitude": 0}]}},
                {"population": "rot", "source": {"sine": {"amplitude": 0.5, "frequency": 4000}}}
            ]);
        })
        .to_string(),
    )
    .unwrap();
    let limits = Limits { max_synapses: 7, max_stimulus_spikes: 1, ..Limits::default() };
    let errors: Vec<String> =
        validate(&job, &limits).unwrap_err().errors.iter().map(std::string::ToString::to_string).collect();
    assert_eq!(
        errors,
        [
            "currents: neurons reached by currents is 8, over the limit of 7",
            "currents: listed current changes is 2, over the limit of 1",
        ]
    );
}

fn with_value(edit: impl FnOnce(&mut serde_json::Value)) -> serde_json::Value {
    let mut value = base();
    edit(&mut value);
    value
}
