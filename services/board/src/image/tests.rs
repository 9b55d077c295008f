//! Images encoded and decoded back, their layouts, and the refusals of bad SRAM.

use super::*;

fn neuron_image() -> PeImage {
    let record = NeuronRecord {
        theta: 1.0,
        beta: 0.5,
        bias: -0.25,
        v_reset: 0.0,
        v_init: 0.1,
        refractory: 9,
        alpha: [0.9, 0.8, 0.99],
        subtract: true,
        adaptation: [0.0; 2],
        izhikevich: [0.0; 4],
        chance: (0, 0, 0),
        conductance: [0.0; 4],
        rise: [0.0; 2],
    };
    PeImage {
        pe: 17,
        neurons: 3,
        steps: 150,
        routing_key: 17 << 8,
        body: std::sync::Arc::new(Body::Neurons {
            model: Model::LifGated,
            params: Values::Each(vec![record; 3]),
            currents: Some(vec![
                Current { targets: vec![0, 2], source: CurrentSource::Steps(vec![(3, 0.5), (9, -0.25)]) },
                Current {
                    targets: vec![1],
                    source: CurrentSource::Sine {
                        amplitude: 0.5,
                        offset: 0.1,
                        frequency: 1 << 26,
                        phase: 9,
                        start: 2,
                        stop: u32::MAX,
                    },
                },
                Current {
                    targets: vec![],
                    source: CurrentSource::Noise {
                        mean: 0.5,
                        stdev: 0.25,
                        seed: 7,
                        interval: 3,
                        start: 0,
                        stop: 40,
                        first: 250,
                    },
                },
            ]),
            table: vec![
                TableEntry {
                    key: 4 << 8,
                    mask: !0xFF,
                    channel: 1,
                    weight: -5,
                    delay: 0,
                    row: Row::AllToAll { self_offset: -250, allow_self: false },
                },
                TableEntry {
                    key: 5 << 8,
                    mask: !0xFF,
                    channel: 0,
                    weight: 12,
                    delay: 3,
                    row: Row::RingShift { src_start: 250, post_start: 0, pop_size: 500, shift: 1 },
                },
                TableEntry {
                    key: 6 << 8,
                    mask: !0xFF,
                    channel: 2,
                    weight: 0,
                    delay: 0,
                    row: Row::List {
                        format: s2_proto::WeightFormat::Int8,
                        rows: vec![vec![(0, 3, 1), (2, -128, 7)], vec![], vec![(1, 127, 0)]],
                    },
                },
                TableEntry {
                    key: 7 << 8,
                    mask: !0xFF,
                    channel: 2,
                    weight: 0,
                    delay: 0,
                    row: Row::List {
                        format: s2_proto::WeightFormat::Int21,
                        rows: vec![vec![(1, -1 << 20, 7), (0, (1 << 20) - 1, 0)], vec![(2, -3, 2)]],
                    },
                },
                TableEntry {
                    key: 7 << 8,
                    mask: !0xFF,
                    channel: 2,
                    weight: 1,
                    delay: 0,
                    row: Row::OneToOne { offset: -2 },
                },
            ],
        }),
        recording: Recording {
            spikes: true,
            voltages: vec![0, 2],
            spike_address: 4096,
            voltage_address: 1 << 20,
            count_address: 1 << 21,
        },
    }
}

fn source_image() -> PeImage {
    PeImage {
        pe: 3,
        neurons: 4,
        steps: 5000,
        routing_key: 3 << 8,
        body: std::sync::Arc::new(Body::Sources {
            programs: vec![
                Program::Stored(vec![1 << 8, (7 << 8) | 3]),
                Program::Periodic(vec![
                    (0, 100, Values::Uniform(10), Values::Each(vec![0, 1, 2, 3])),
                    (100, 5000, Values::Each(vec![5, 6, 7, 8]), Values::Uniform(0)),
                ]),
                Program::Poisson {
                    seed: 42,
                    start: 0,
                    stop: u32::MAX,
                    first: 250,
                    thresholds: Values::Each(vec![0, 1 << 31, 1 << 32, 7]),
                    refractory: None,
                },
                Program::Poisson {
                    seed: 7,
                    start: 3,
                    stop: 90,
                    first: 250,
                    thresholds: Values::Uniform(1 << 30),
                    refractory: Some(Values::Each(vec![0, 2, 5, 1])),
                },
            ],
        }),
        recording: Recording::default(),
    }
}

#[test]
fn every_region_round_trips() {
    for image in [neuron_image(), source_image()] {
        let bytes = encode(&image);
        assert_eq!(bytes.len(), layout(&image).written());
        assert_eq!(decode(&bytes).unwrap(), image);
    }
}

#[test]
fn layout_counts_the_state_the_loader_does_not_write() {
    let image = neuron_image();
    let layout = layout(&image);
    assert_eq!(
        layout.regions.last().unwrap(),
        // Three neurons, their records with the biases in force, and a cursor for each of three currents.
        &(
            Region::State,
            layout.written().next_multiple_of(4),
            STATE_BYTES_PER_PE
                + 3 * STATE_BYTES_PER_NEURON
                + 3 * record_bytes(Model::LifGated)
                + 3 * STATE_BYTES_PER_CURRENT
        )
    );
    assert!(layout.over_budget().is_none());
}

#[test]
fn truncated_and_foreign_images_are_errors() {
    let bytes = encode(&neuron_image());
    assert!(matches!(decode(&bytes[..bytes.len() - 3]), Err(ImageError::Truncated { .. })));
    assert_eq!(decode(&[0; 64]), Err(ImageError::BadMagic(0)));
    // The state region moved over the population table: refused here and by the PE program.
    let mut overlapping = bytes.clone();
    let table =
        layout(&neuron_image()).regions[Region::ALL.iter().position(|r| *r == Region::PopulationTable).unwrap()].1;
    overlapping[12 + 8 * 8..12 + 8 * 8 + 4].copy_from_slice(&(table as u32).to_le_bytes());
    assert!(matches!(decode(&overlapping), Err(ImageError::Overlap { region: "state", .. })));
    let mut sram = vec![0u32; crate::chip::SRAM_BYTES_PER_PE / 4];
    bytemuck::cast_slice_mut::<u32, u8>(&mut sram)[..overlapping.len()].copy_from_slice(&overlapping);
    assert_eq!(crate::firmware::BootedPe::boot(&mut sram).err(), Some(crate::firmware::BootError::RegionsOverlap));
}
