//! The optimal benchmark (steady, no surrogate) against an exhaustive search on the exact steady
//! plant: for the first 10 demand vectors of each of the settle test's two sets (`CASES=N`: the
//! first N), a coarse grid over every command of every pump on/off pattern (13 speeds in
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
