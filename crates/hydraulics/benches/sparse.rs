//! Benchmarks of the head-matrix factorisation ([`hydraulics::sparse::SparseLdl`]) on large
//! networks, 1,000 to 20,000 unknowns:
//! - `analysis/<case>`: `SparseLdl::new`, the ordering and the symbolic factor, done once per
//!   network;
//! - `factor_solve/<case>`: one numeric factorisation and one solve, done every Newton trial.
//!
//! The fill (entries of L below the diagonal) of every case is printed before the timings.
//! Cases: generated buildings and districts (`hydraulics::generate`, trees and one ring main:
//! little fill) and seeded city-like meshes (a street grid with a tenth of its blocks' streets
//! missing and diagonal cross streets, the hard case for fill).
//!
//! Run: `cargo bench -p hydraulics --bench sparse`.

use std::hint::black_box;
use std::time::Duration;

use criterion::{BenchmarkId, Criterion, criterion_group, criterion_main};
use hydraulics::Network;
use hydraulics::generate::{BuildingSpec, building, district};
use hydraulics::sparse::{Slot, SparseLdl};

/// A head-matrix pattern: unknowns and the links between two unknowns.
struct Case {
    name: String,
    n: usize,
    edges: Vec<(usize, usize)>,
}

/// The head matrix of a network: one unknown per junction, one off-diagonal entry per link
/// between two junctions (links to a fixed head only add to the diagonal).
fn head_matrix(network: &Network) -> Case {
    let mut unknown = vec![None; network.nodes.len()];
    let mut n = 0;
    for (i, node) in network.nodes.iter().enumerate() {
        if node.fixed_head().is_none() {
            unknown[i] = Some(n);
            n += 1;
        }
    }
    let edges = network.links.iter().filter_map(|l| Some((unknown[l.from]?, unknown[l.to]?))).collect();
    Case { name: format!("{}_n{n}", network.name), n, edges }
}

/// SplitMix64: a seeded generator, so that every run benches the same meshes.
struct SplitMix(u64);

impl SplitMix {
    fn next(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }

    /// Uniform in [0, 1).
    fn unit(&mut self) -> f64 {
        (self.next() >> 11) as f64 / (1u64 << 53) as f64
    }
}

/// A city-like mesh of `side` × `side` junctions: each street of the grid is there with
/// probability 0.9, and each junction has a diagonal cross street with probability 0.1.
fn city_mesh(side: usize, seed: u64) -> Case {
    let mut rng = SplitMix(seed);
    let mut edges = Vec::new();
    let at = |r: usize, c: usize| r * side + c;
    for r in 0..side {
        for c in 0..side {
            if c + 1 < side && rng.unit() < 0.9 {
                edges.push((at(r, c), at(r, c + 1)));
            }
            if r + 1 < side && rng.unit() < 0.9 {
                edges.push((at(r, c), at(r + 1, c)));
            }
            if r + 1 < side && c + 1 < side && rng.unit() < 0.1 {
                edges.push((at(r, c), at(r + 1, c + 1)));
            }
        }
    }
    Case { name: format!("city_{side}x{side}_n{}", side * side), n: side * side, edges }
}

fn cases() -> Vec<Case> {
    let generated = [
        // zones of many consumers on short riser steps, within the pump's reach
        building(&BuildingSpec { step_m: 0.1, ..BuildingSpec::new(10, 50, 1) }),
        building(&BuildingSpec { step_m: 0.01, ..BuildingSpec::new(20, 500, 2) }),
        district(20, &BuildingSpec::new(5, 10, 1)),
        district(100, &BuildingSpec { step_m: 0.1, ..BuildingSpec::new(5, 20, 1) }),
    ];
    let mut cases: Vec<Case> =
        generated.iter().map(|net| head_matrix(net.as_ref().expect("generated networks are valid"))).collect();
    cases.extend([32, 71, 100, 142].map(|side| city_mesh(side, 18)));
    cases
}

/// Where each link adds to the matrix (its two diagonal entries and the one between), found
/// once, as the solver does.
fn link_slots(ldl: &SparseLdl, case: &Case) -> Vec<[Slot; 3]> {
    let slot = |i, j| ldl.slot(i, j).expect("in the pattern");
    case.edges.iter().map(|&(a, b)| [slot(a, a), slot(b, b), slot(a, b)]).collect()
}

/// Assemble a Laplacian with conductances in [0.5, 2) plus a small diagonal (every junction
/// with a weak link to a fixed head): symmetric positive definite on any pattern.
fn assemble(ldl: &mut SparseLdl, slots: &[[Slot; 3]], diagonal: &[Slot], conductance: &[f64]) {
    ldl.clear();
    for (&[from, to, between], &g) in slots.iter().zip(conductance) {
        ldl.add(from, g);
        ldl.add(to, g);
        ldl.add(between, -g);
    }
    for &slot in diagonal {
        ldl.add(slot, 1e-3);
    }
}

fn sparse(c: &mut Criterion) {
    let cases = cases();
    for case in &cases {
        let ldl = SparseLdl::new(case.n, &case.edges);
        println!(
            "fill {:>28}: n = {:>6}, links = {:>6}, nnz(L) = {:>8} ({:.2} per unknown)",
            case.name,
            case.n,
            case.edges.len(),
            ldl.factor_nonzeros(),
            ldl.factor_nonzeros() as f64 / case.n as f64
        );
    }
    let mut group = c.benchmark_group("analysis");
    group.sample_size(10).measurement_time(Duration::from_secs(3));
    for case in &cases {
        group.bench_function(BenchmarkId::from_parameter(&case.name), |bench| {
            bench.iter(|| black_box(SparseLdl::new(case.n, &case.edges)))
        });
    }
    group.finish();
    let mut group = c.benchmark_group("factor_solve");
    group.sample_size(20).measurement_time(Duration::from_secs(3));
    for case in &cases {
        let mut rng = SplitMix(7);
        let conductance: Vec<f64> = case.edges.iter().map(|_| 0.5 + 1.5 * rng.unit()).collect();
        let rhs: Vec<f64> = (0..case.n).map(|_| rng.unit() - 0.5).collect();
        let mut ldl = SparseLdl::new(case.n, &case.edges);
        let slots = link_slots(&ldl, case);
        let diagonal: Vec<Slot> = (0..case.n).filter_map(|i| ldl.slot(i, i)).collect();
        let mut x = rhs.clone();
        group.bench_function(BenchmarkId::from_parameter(&case.name), |bench| {
            bench.iter(|| {
                assemble(&mut ldl, &slots, &diagonal, &conductance);
                ldl.factor().expect("SPD");
                x.copy_from_slice(&rhs);
                ldl.solve(&mut x);
                black_box(x[0])
            })
        });
    }
    group.finish();
}

criterion_group!(benches, sparse);
criterion_main!(benches);
