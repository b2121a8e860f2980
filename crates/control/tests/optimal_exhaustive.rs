//! The optimal benchmark (steady, no surrogate) against exhaustive searches on the exact steady
//! plant.
//!
//! Which pump patterns it searches: on generated buildings of 1 … 6 pumps (1 … 6 zones in series,
//! and sets of 3, 2 × 2 and 3 × 2 parallel pumps), 20 seeded demand vectors each, its reduced
//! search and the one-switch descent land where the enumeration of every one of the 2^P patterns
//! does (`PatternSearch::Exhaustive`, the same search of each pattern).
//!
//! How well it searches a pattern, on the booster station: for the first 10 demand vectors of
//! each of the settle test's two sets (`CASES=N`: the first N), a coarse grid over every command of every pump on/off pattern (13 speeds in
//! [n_min, n_max] per running pump, openings 0, ½, 1 per valve), the best 8 grid points of each
//! pattern refined by a derivative-free pattern search (Hooke–Jeeves). Nothing of the
//! benchmark's own search (Levenberg–Marquardt, its starts, its lifts, its warm-started solver) is
//! used: each cost is that of `Agents::observe_steady` and `Agents::costs`.

mod common;

use agents::{AgentKind, Agents};
use common::{SETTLE_SEEDS, benchmark, demand_cases, env_or, steady_cost};
use hydraulics::Network;

/// Levels of the coarse grid per running pump's speed and per valve opening (ends included).
const PUMP_LEVELS: usize = 13;
const VALVE_LEVELS: usize = 3;
/// Grid points refined per pump pattern.
const REFINED: usize = 8;
/// The pattern search ends when its step falls below this share of a command's range.
const FINEST: f64 = 1e-7;

/// Each command's box for every pump on/off pattern: a pump off is held at 0, a running one
/// spans [n_min, n_max], a valve [0, 1].
fn patterns(net: &Network, agents: &Agents) -> Vec<Vec<(f64, f64)>> {
    let ranges = learning::dataset::command_ranges(net, agents);
    let pumps: Vec<usize> = (0..agents.len()).filter(|&i| agents.list[i].kind == AgentKind::Pump).collect();
    (0..1usize << pumps.len())
        .map(|pattern| {
            let mut bounds = ranges.clone();
            for (b, &i) in pumps.iter().enumerate() {
                if pattern & (1 << b) != 0 {
                    bounds[i] = (0.0, 0.0);
                }
            }
            bounds
        })
        .collect()
}

/// Every point of the grid in `bounds`, `levels[i]` levels for command i (a fixed command is
/// one level).
fn grid(bounds: &[(f64, f64)], levels: &[usize]) -> Vec<Vec<f64>> {
    let mut points = vec![Vec::new()];
    for (&(lo, hi), &count) in bounds.iter().zip(levels) {
        let levels: Vec<f64> = if lo < hi {
            (0..count).map(|k| lo + (hi - lo) * k as f64 / (count - 1) as f64).collect()
        } else {
            vec![lo]
        };
        points = points.iter().flat_map(|p| levels.iter().map(move |&x| [p.as_slice(), &[x]].concat())).collect();
    }
    points
}

/// Hooke–Jeeves pattern search for the least of `f` in `bounds` from `x`: exploratory moves of
/// ± step · (hi − lo) along each command, a pattern move along the last success, the step (from
/// ¼) halved where no move gains, down to `FINEST`.
fn pattern_search(f: &mut dyn FnMut(&[f64]) -> f64, mut x: Vec<f64>, bounds: &[(f64, f64)]) -> (Vec<f64>, f64) {
    let mut fx = f(&x);
    let mut step = 0.25;
    let explore = |f: &mut dyn FnMut(&[f64]) -> f64, mut y: Vec<f64>, mut fy: f64, step: f64| {
        for (i, &(lo, hi)) in bounds.iter().enumerate() {
            if lo >= hi {
                continue;
            }
            for sign in [1.0, -1.0] {
                let mut trial = y.clone();
                trial[i] = (y[i] + sign * step * (hi - lo)).clamp(lo, hi);
                let ft = f(&trial);
                if ft < fy {
                    (y, fy) = (trial, ft);
                    break;
                }
            }
        }
        (y, fy)
    };
    while step >= FINEST {
        let (mut moved, mut fm) = explore(f, x.clone(), fx, step);
        if fm >= fx {
            step *= 0.5;
            continue;
        }
        // Pattern moves: on along the direction that gained, while it keeps gaining.
        loop {
            let ahead: Vec<f64> =
                moved.iter().zip(&x).zip(bounds).map(|((&m, &b), &(lo, hi))| (2.0 * m - b).clamp(lo, hi)).collect();
            (x, fx) = (moved, fm);
            let f_ahead = f(&ahead);
            let (next, f_next) = explore(f, ahead, f_ahead, step);
            if f_next >= fx {
                break;
            }
            (moved, fm) = (next, f_next);
        }
    }
    (x, fx)
}

/// The exhaustive search's best commands and cost for `demands`, and how many steady states it
/// solved.
fn exhaustive(net: &Network, agents: &Agents, demands: &[f64]) -> ((Vec<f64>, f64), usize) {
    let mut evaluations = 0;
    let mut cost = |u: &[f64]| {
        evaluations += 1;
        steady_cost(net, agents, u, demands)
    };
    let levels: Vec<usize> =
        agents.list.iter().map(|a| if a.kind == AgentKind::Pump { PUMP_LEVELS } else { VALVE_LEVELS }).collect();
    let mut best: (Vec<f64>, f64) = (Vec::new(), f64::INFINITY);
    for bounds in patterns(net, agents) {
        let mut scored: Vec<(f64, Vec<f64>)> = grid(&bounds, &levels).into_iter().map(|u| (cost(&u), u)).collect();
        scored.sort_by(|a, b| a.0.total_cmp(&b.0));
        for (_, start) in scored.into_iter().take(REFINED) {
            let found = pattern_search(&mut cost, start, &bounds);
            if found.1 < best.1 {
                best = found;
            }
        }
    }
    (best, evaluations)
}

/// How far above the exhaustive search's best the benchmark may land (global cost): twice the
/// benchmark's measured resolution, and 3·10⁻⁴ of the smallest optimum of the 20 cases (0.0033),
/// so far below the settle test's 2 % that what the benchmark misses cannot decide that test.
const TOLERANCE: f64 = 2.0 * common::RESOLUTION;

#[test]
fn slow_the_benchmark_is_no_dearer_than_an_exhaustive_search_on_20_demand_vectors() {
    let (net, agents) = agents::booster_station();
    let surrogate = learning::Surrogate::shipped(&net.name).unwrap();
    // The first cases of each of the settle test's sets: the benchmark as that test uses it
    // (guided by the surrogate) and as asked of it here (without).
    let cases = env_or("CASES", 10);
    let (mut gaps, mut failed, mut missed) = (Vec::new(), Vec::new(), 0);
    for seed in SETTLE_SEEDS {
        for (k, demands) in demand_cases(&agents, seed, cases).iter().enumerate() {
            let ((u_search, searched), evaluations) = exhaustive(&net, &agents, demands);
            let (u_bench, bench) = benchmark(&net, &agents, None, demands);
            let (_, guided) = benchmark(&net, &agents, surrogate.clone(), demands);
            let gap = bench - searched;
            eprintln!(
                "seed {seed} case {k}: benchmark {bench:.9}, guided {guided:.9}, exhaustive {searched:.9} \
                 ({evaluations} steady states); benchmark − exhaustive {gap:+.2e}, guided {:+.2e}\n  \
                 benchmark  {u_bench:.4?}\n  exhaustive {u_search:.4?}",
                guided - searched
            );
            gaps.extend([gap, guided - searched]);
            // Where the search misses a narrow valley past a pump's lift threshold.
            missed += usize::from(gap < -TOLERANCE);
            if gap.max(guided - searched) > TOLERANCE {
                failed.push(format!("seed {seed} case {k}: {gap:+.2e}, guided {:+.2e}", guided - searched));
            }
        }
    }
    gaps.sort_by(f64::total_cmp);
    eprintln!(
        "benchmark − exhaustive (with and without the surrogate): max {:+.2e}, median {:+.2e}, min {:+.2e}; \
         the benchmark lower by more than {TOLERANCE:.0e} in {missed} of {} cases",
        gaps[gaps.len() - 1],
        gaps[gaps.len() / 2],
        gaps[0],
        gaps.len() / 2
    );
    assert!(failed.is_empty(), "the benchmark lands more than {TOLERANCE:.0e} above the exhaustive search: {failed:?}");
}

/// The generated plants of the pattern search's test, P = 1 … 6 pumps: buildings of 1 … 6 zones
/// of 2 consumers (the pumps in series), and sets of parallel pumps — one zone of 3, two zones
/// of 2, three zones of 2.
fn pattern_plants() -> Vec<Network> {
    let series = (1..=6).map(|zones| hydraulics::generate::BuildingSpec::new(zones, 2, 1));
    let parallel = [(1, 3), (2, 2), (3, 2)].map(|(zones, k)| hydraulics::generate::BuildingSpec::new(zones, 2, k));
    series.chain(parallel).map(|spec| hydraulics::generate::building(&spec).unwrap()).collect()
}

/// `count` random demand vectors from `seed` for a generated plant: each consumer draws
/// nothing with probability 0.3 (so that a zone may draw nothing and its pumps may stop), else
/// 0 … 0.8 m³/h.
fn sparse_demand_cases(agents: &Agents, seed: u64, count: usize) -> Vec<Vec<f64>> {
    let mut uniform = common::uniform(seed);
    (0..count)
        .map(|_| {
            agents
                .list
                .iter()
                .map(|a| match a.kind {
                    AgentKind::Valve if uniform() >= 0.3 => 0.8 * uniform(),
                    _ => 0.0,
                })
                .collect()
        })
        .collect()
}

/// How far above the exhaustive enumeration the reduced search and the descent may land
/// (global cost). Measured over the 180 cases: at most 5.7·10⁻¹¹ above it, and at most
/// 7·10⁻⁵ below it (each cost is that of the commands solved again from cold by
/// `Agents::observe_steady`, not the search's own warm-started one); the patterns searched:
/// 4,280 exhaustive, 2,019 reduced, 971 by the descent.
const PATTERN_TOLERANCE: f64 = 1e-9;

#[test]
fn slow_the_reduced_pattern_search_finds_the_exhaustive_enumerations_optimum_on_plants_of_1_to_6_pumps() {
    use control::optimal::{Optimal, PatternSearch};
    let cases = env_or("CASES", 20);
    let (mut failed, mut gaps, mut descent_gaps) = (Vec::new(), Vec::new(), Vec::new());
    for net in pattern_plants() {
        let agents = Agents::from_network(&net, &agents::CostWeights::default());
        let pumps = agents.pumps().count();
        let mut searched = [0; 3];
        for (k, demands) in sparse_demand_cases(&agents, 20261217, cases).iter().enumerate() {
            let optimum = |method| {
                let mut benchmark = Optimal::new(&net, &agents, None).with_pattern_search(method);
                let found = common::steady_optimum(&mut benchmark, &net, &agents, demands);
                (found, benchmark.patterns_searched)
            };
            let ((u_all, all), n_all) = optimum(PatternSearch::Exhaustive);
            let ((u_reduced, reduced), n_reduced) = optimum(PatternSearch::Reduced);
            let ((u_descent, descent), n_descent) = optimum(PatternSearch::Descent);
            for (n, count) in searched.iter_mut().zip([n_all, n_reduced, n_descent]) {
                *n += count;
            }
            gaps.push(reduced - all);
            descent_gaps.push(descent - all);
            for (method, cost, u) in [("reduced", reduced, &u_reduced), ("descent", descent, &u_descent)] {
                if (cost - all).is_nan() || cost - all > PATTERN_TOLERANCE {
                    failed.push(format!("{} case {k}: {method} {cost} vs {all}\n  {u:.4?}\n  {u_all:.4?}", net.name));
                }
            }
        }
        eprintln!(
            "{} (P = {pumps}): patterns searched: {} exhaustive, {} reduced, {} by descent",
            net.name, searched[0], searched[1], searched[2]
        );
    }
    let summary = |gaps: &mut Vec<f64>| {
        gaps.sort_by(f64::total_cmp);
        let above = gaps.iter().filter(|&&g| g > PATTERN_TOLERANCE).count();
        format!(
            "max {:+.2e}, median {:+.2e}, min {:+.2e}; above by more than {PATTERN_TOLERANCE:.0e} in {above} of {}",
            gaps[gaps.len() - 1],
            gaps[gaps.len() / 2],
            gaps[0],
            gaps.len()
        )
    };
    eprintln!("reduced − exhaustive: {}", summary(&mut gaps));
    eprintln!("descent − exhaustive: {}", summary(&mut descent_gaps));
    assert!(failed.is_empty(), "above the enumeration's optimum by more than {PATTERN_TOLERANCE:.0e}: {failed:#?}");
}
