//! The multicast router tables of a chip run, built the way SpiNNaker toolchains build them: each
//! sending PE's spikes follow a tree of the board's links from its chip to every chip that has
//! a receiving PE; every chip on the tree gets a key/mask entry for that PE's key, except where
//! the packet only passes straight through (the router's default route does that without an
//! entry); and a table with more entries than the router holds is compressed — entries with the
//! same route merged into one whose mask ignores the bits in which their keys differ, as long as
//! the merged entry catches no key that reaches the chip with another route. A table that does not
//! fit even then is an error naming the chip.

use crate::board::{Layout, Route, RouterEntry, Tree};
use crate::chip::KEY_PE_MASK;

/// Spikes of one sending PE and the dense PEs that receive them: all of its spikes, or those of
/// a block of its neurons (the key's neuron bits above the mask's).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Net {
    /// The sending PE (dense board index).
    pub source: u16,
    /// The key of its spikes (`chip::spike_key(pe, first neuron of the block)`).
    pub key: u32,
    /// The key bits that select the net's spikes: `KEY_PE_MASK` for all of the PE's, more for
    /// a block of its neurons.
    pub mask: u32,
    /// The PEs that receive them (dense board indices).
    pub targets: Vec<u16>,
}

impl Net {
    /// All of `source`'s spikes, sent with `key`, to `targets`.
    pub fn whole(source: u16, key: u32, targets: Vec<u16>) -> Net {
        Net { source, key, mask: KEY_PE_MASK, targets }
    }
}

/// Why a chip run cannot be routed.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum RoutingError {
    /// A chip's table has more entries than its router, even compressed.
    #[error("chip ({x}, {y}) needs {entries} router entries even compressed ({uncompressed} before); its router holds {capacity}")]
    TableFull {
        /// The chip (board order).
        chip: usize,
        /// Its x coordinate.
        x: u8,
        /// Its y coordinate.
        y: u8,
        /// Entries after compression.
        entries: usize,
        /// Entries before compression.
        uncompressed: usize,
        /// Entries its router holds.
        capacity: usize,
    },
    /// Two nets send the same key: the routers could not tell their packets apart.
    #[error("PEs {first} and {second} send the same key {key:#x}")]
    DuplicateKey {
        /// The key (neuron bits clear).
        key: u32,
        /// The first PE that sends it.
        first: u16,
        /// The second.
        second: u16,
    },
    /// A net names a PE the board does not have.
    #[error("PE {pe} is not on the board ({pes} user PEs)")]
    NoSuchPe {
        /// The PE named.
        pe: u16,
        /// User PEs of the board.
        pes: usize,
    },
}

/// Every chip's router table (board order), and what building them took.
#[derive(Debug, Clone, PartialEq, Eq, Default)]
pub struct RouterTables {
    /// Each chip's entries, first match first.
    pub chips: Vec<Vec<RouterEntry>>,
    /// Entries before compression, summed over the chips.
    pub uncompressed_entries: usize,
    /// Chips whose table was compressed.
    pub compressed_chips: usize,
}

impl RouterTables {
    /// Entries in all tables.
    pub fn entries(&self) -> usize {
        self.chips.iter().map(Vec::len).sum()
    }
}

/// The router tables that carry every net of `nets` on `layout`'s board, each chip's at most
/// `capacity` entries.
pub fn build(layout: &Layout, nets: &[Net], capacity: usize) -> Result<RouterTables, RoutingError> {
    let (pes, chips) = (layout.kind.user_pes(), layout.chips.len());
    // What reaches each chip: (key, Some(route)) for an entry, (key, None) for a packet that the
    // default route carries straight through, which no entry may catch.
    let mut reached: Vec<Vec<Reached>> = vec![Vec::new(); chips];
    let mut trees: Vec<Option<Tree>> = vec![None; chips];
    let mut senders: std::collections::HashMap<u32, u16> = std::collections::HashMap::with_capacity(nets.len());
    for net in nets {
        let (key, mask) = (net.key & net.mask, net.mask | KEY_PE_MASK);
        match senders.insert(key & KEY_PE_MASK, net.source) {
            Some(first) if first != net.source => {
                return Err(RoutingError::DuplicateKey { key: key & KEY_PE_MASK, first, second: net.source })
            }
            _ => {}
        }
        if let Some(&pe) = std::iter::once(&net.source).chain(&net.targets).find(|&&pe| pe as usize >= pes) {
            return Err(RoutingError::NoSuchPe { pe, pes });
        }
        let (root, _) = Layout::place(net.source);
        if net.targets.is_empty() {
            // Its packets still reach its own router, and no merged entry may send them on.
            reached[root].push(Reached { key, mask, route: None });
            continue;
        }
        let tree = trees[root].get_or_insert_with(|| layout.tree(root));
        let mut routes: Vec<Option<Route>> = vec![None; chips];
        for &target in &net.targets {
            let (chip, local) = Layout::place(target);
            routes[chip].get_or_insert_with(Route::default).add_pe(local);
            // Up the tree to the root, adding each hop's link to its parent's route.
            let mut at = chip;
            while let Some((parent, link)) = tree[at] {
                let route = routes[parent].get_or_insert_with(Route::default);
                let known = route.links & link.bit() != 0;
                route.links |= link.bit();
                if known {
                    break;
                }
                at = parent;
            }
        }
        for (chip, route) in routes.into_iter().enumerate() {
            let Some(route) = route else { continue };
            let passing = tree[chip].is_some_and(|(_, arrived)| route.pes == [0; 5] && route.links == arrived.bit());
            reached[chip].push(Reached { key, mask, route: (!passing).then_some(route) });
        }
    }
    let mut tables = RouterTables { chips: Vec::with_capacity(chips), ..RouterTables::default() };
    for (chip, reached) in reached.into_iter().enumerate() {
        let uncompressed: Vec<RouterEntry> =
            reached.iter().filter_map(|r| Some(RouterEntry { key: r.key, mask: r.mask, route: r.route? })).collect();
        tables.uncompressed_entries += uncompressed.len();
        if uncompressed.len() <= capacity {
            tables.chips.push(uncompressed);
            continue;
        }
        // Compressed over sending PEs: a PE whose blocks take one route here is one key; one
        // whose blocks take different routes keeps its blocks' entries, first, and is a key no
        // merged entry may cover.
        let mut by_pe: std::collections::BTreeMap<u32, Vec<&Reached>> = std::collections::BTreeMap::new();
        for r in &reached {
            by_pe.entry(r.key & KEY_PE_MASK).or_default().push(r);
        }
        let mut compressed = Vec::new();
        let keys: Vec<(u32, Way)> = by_pe
            .into_iter()
            .map(|(pe_key, blocks)| {
                if blocks.iter().all(|b| b.route == blocks[0].route) {
                    (pe_key, Way::Route(blocks[0].route))
                } else {
                    compressed.extend(
                        blocks.iter().filter_map(|b| Some(RouterEntry { key: b.key, mask: b.mask, route: b.route? })),
                    );
                    (pe_key, Way::Blocks(pe_key))
                }
            })
            .collect();
        if let Node::Uniform(Way::Route(Some(route))) = aggregate(&keys, 0, 0, &mut compressed) {
            compressed.push(RouterEntry { key: 0, mask: 0, route });
        }
        if compressed.len() > capacity {
            let (x, y) = layout.chips[chip];
            return Err(RoutingError::TableFull {
                chip,
                x,
                y,
                entries: compressed.len(),
                uncompressed: uncompressed.len(),
                capacity,
            });
        }
        tables.compressed_chips += 1;
        tables.chips.push(compressed);
    }
    Ok(tables)
}

/// A net's packets arriving at a chip: their key and mask, and the route of its entry (None:
/// they pass by the default route, and no entry may catch them).
#[derive(Clone)]
struct Reached {
    key: u32,
    mask: u32,
    route: Option<Route>,
}

/// What the packets of one sending PE do at a chip, for compression.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Way {
    /// All take this route (None: the default route).
    Route(Option<Route>),
    /// Its blocks take different routes, by entries of their own (the PE's key, so that no two
    /// PEs' are equal).
    Blocks(u32),
}

/// What a subtree of the key space holds.
enum Node {
    /// No key that reaches the chip.
    Empty,
    /// Keys that all go one way.
    Uniform(Way),
    /// Keys of different ways; their entries are already written.
    Mixed,
}

/// Prefix aggregation over the sorted `keys` that share their top `depth` bits with `prefix`:
/// a subtree whose reached keys all take one route becomes one entry, and unreached keys are
/// anyone's. Writes the entries of mixed subtrees' uniform children into `out` and says what
/// the subtree holds. Masks never look below the neuron bits.
fn aggregate(keys: &[(u32, Way)], prefix: u32, depth: u32, out: &mut Vec<RouterEntry>) -> Node {
    let Some(&(_, first)) = keys.first() else { return Node::Empty };
    if keys.iter().all(|&(_, way)| way == first) {
        return Node::Uniform(first);
    }
    // Keys are distinct above the neuron bits, so a mixed subtree is never deeper than 24.
    let bit = 1u32 << (31 - depth);
    let split = keys.partition_point(|&(key, _)| key & bit == 0);
    let children = [(&keys[..split], prefix), (&keys[split..], prefix | bit)];
    let mask = !(u32::MAX >> (depth + 1));
    for (part, child_prefix) in children {
        if let Node::Uniform(Way::Route(Some(route))) = aggregate(part, child_prefix, depth + 1, out) {
            out.push(RouterEntry { key: child_prefix, mask, route });
        }
    }
    Node::Mixed
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::board::{walk, BoardKind};
    use crate::chip::{spike_key, PES_USER};
    use proptest::prelude::*;

    /// Every net's packets reach exactly its targets, once each, and nothing is dropped.
    fn check_delivery(layout: &Layout, tables: &RouterTables, nets: &[Net]) {
        for net in nets {
            // The first, a middle and the last neuron of the net's block.
            let block = !net.mask & 0xFF;
            for neuron in [0, block / 2 + 1, block].map(|k| (net.key & net.mask) | k.min(block)) {
                let walked = walk(layout, &tables.chips, net.source, neuron);
                assert!(walked.dropped.is_empty(), "net {net:?} dropped at {:?}", walked.dropped);
                let mut got = walked.delivered.clone();
                got.sort_unstable();
                let mut want = net.targets.clone();
                want.sort_unstable();
                want.dedup();
                assert_eq!(got, want, "net from PE {}", net.source);
            }
        }
    }

    /// Sending PEs, each with one net or its neurons split into 2 or 4 blocks of their own.
    fn nets_strategy(kind: BoardKind) -> impl Strategy<Value = Vec<Net>> {
        let pes = kind.user_pes() as u16;
        let targets = proptest::collection::vec(proptest::collection::vec(0..pes, 0..12), 4);
        proptest::collection::btree_map(0..pes, (0u32..3, targets), 1..80).prop_map(|map| {
            map.into_iter()
                .flat_map(|(source, (split, targets))| {
                    let size = 256 >> split;
                    (0..1u32 << split).zip(targets).map(move |(block, targets)| Net {
                        source,
                        key: spike_key(source, (block * size) as u8),
                        mask: KEY_PE_MASK | (0xFF & !(size - 1)),
                        targets,
                    })
                })
                .collect::<Vec<_>>()
        })
    }

    #[test]
    fn a_one_chip_run_needs_one_entry_per_sending_pe() {
        let layout = BoardKind::OneChip.layout();
        let nets = vec![Net::whole(0, spike_key(0, 0), vec![1, 2]), Net::whole(1, spike_key(1, 0), vec![])];
        let tables = build(&layout, &nets, 1024).unwrap();
        assert_eq!(tables.chips.len(), 1);
        assert_eq!(tables.chips[0].len(), 1);
        check_delivery(&layout, &tables, &nets);
    }

    #[test]
    fn packets_pass_straight_through_chips_without_entries() {
        // On the 48-chip board, from chip (0, 3) east to chip (7, 3): seven hops east, and the
        // six chips in between need no entry.
        let layout = BoardKind::FortyEightChips.layout();
        let chip = |xy| layout.chips.iter().position(|&c| c == xy).unwrap() as u16;
        let (from, to) = (chip((0, 3)) * PES_USER as u16, chip((7, 3)) * PES_USER as u16 + 5);
        let nets = vec![Net::whole(from, spike_key(from, 0), vec![to])];
        let tables = build(&layout, &nets, 1024).unwrap();
        assert_eq!(tables.entries(), 2, "{:?}", tables.chips);
        let walked = walk(&layout, &tables.chips, from, spike_key(from, 3));
        assert_eq!(walked.delivered, [to]);
        assert_eq!(walked.hops, 7);
        assert_eq!(walked.links.len(), 7);
    }

    #[test]
    fn two_senders_of_one_key_are_refused() {
        let layout = BoardKind::FourChips.layout();
        let nets = [Net::whole(3, spike_key(3, 0), vec![200]), Net::whole(4, spike_key(3, 9), vec![300])];
        let error = build(&layout, &nets, 1).unwrap_err();
        assert_eq!(error, RoutingError::DuplicateKey { key: spike_key(3, 0), first: 3, second: 4 });
    }

    #[test]
    fn a_full_table_is_compressed_and_an_impossible_one_is_named() {
        // 148 PEs of chip 0 each send to their own neighbour PE on chip 1: every route
        // differs, and a router of 16 entries cannot hold chip 1's table.
        let layout = BoardKind::FourChips.layout();
        let nets: Vec<Net> = (0..148u16).map(|pe| Net::whole(pe, spike_key(pe, 0), vec![148 + pe])).collect();
        let error = build(&layout, &nets, 16).unwrap_err();
        assert!(matches!(error, RoutingError::TableFull { chip: 1, x: 1, y: 0, capacity: 16, .. }), "{error}");
        assert!(error.to_string().contains("chip (1, 0)"), "{error}");
        // The same PEs all sending to one PE of chip 3 compress to one entry per chip.
        let nets: Vec<Net> = (0..148u16).map(|pe| Net::whole(pe, spike_key(pe, 0), vec![3 * 148])).collect();
        let tables = build(&layout, &nets, 16).unwrap();
        assert_eq!(tables.chips.iter().map(Vec::len).collect::<Vec<_>>(), [1, 0, 0, 1]);
        assert_eq!(tables.uncompressed_entries, 2 * 148);
        check_delivery(&layout, &tables, &nets);
    }

    proptest! {
        #![proptest_config(ProptestConfig { cases: 48, ..ProptestConfig::default() })]

        #[test]
        fn every_net_reaches_exactly_its_targets(nets in nets_strategy(BoardKind::FortyEightChips), capacity in 4usize..64) {
            let layout = BoardKind::FortyEightChips.layout();
            match build(&layout, &nets, capacity) {
                Ok(tables) => {
                    prop_assert!(tables.chips.iter().all(|t| t.len() <= capacity));
                    check_delivery(&layout, &tables, &nets);
                }
                Err(RoutingError::TableFull { entries, capacity: c, .. }) => prop_assert!(entries > c),
                Err(e) => prop_assert!(false, "{e}"),
            }
        }

        #[test]
        fn compression_changes_no_delivery(nets in nets_strategy(BoardKind::FourChips)) {
            let layout = BoardKind::FourChips.layout();
            let full = build(&layout, &nets, 1024).unwrap();
            check_delivery(&layout, &full, &nets);
            if let Ok(tight) = build(&layout, &nets, 2) {
                check_delivery(&layout, &tight, &nets);
            }
        }
    }
}
