//! The qualitative findings of the paper's section 3, each checked against our numbers: "paper
//! claim → our result". A claim holds (`holds: true`), does not hold (`false`, with the numbers
//! that break it), or is not tested (`null`) when a controller it needs is not available; its
//! evidence gives the numbers either way. Thresholds that make "a little" or "quickly" testable
//! are part of the claim's text.

use serde::Serialize;

use crate::reproduce::{CONVENTIONAL, MARKET, NEW_APPROACHES, STARTUP, conventional_label};
use crate::results::{ControllerRow, Results, SETTLE_TOLERANCE};

/// "A little" above MPC (Fig. 6): at most 10 % more.
const DMPC_MARGIN: f64 = 0.10;
/// "Quickly" (Fig. 8): every demand met within this time of its start (s).
const QUICK_S: f64 = 3.0;
/// "No influence" (§3.2): the bidding rounds change the market's cost by at most 1 %.
const NO_INFLUENCE: f64 = 0.01;
/// The pump that the start-up needs last "runs before it is needed" in more than half of the
/// samples before its subsystem demands.
const RUNS_SHARE: f64 = 0.5;

/// One finding of the paper and what our numbers say of it.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Claim {
    pub id: String,
    /// The finding, as a test.
    pub claim: String,
    /// Where the paper makes it.
    pub paper: String,
    /// The controllers it needs.
    pub needs: Vec<String>,
    /// `true` holds, `false` does not hold, `null` not tested.
    pub holds: Option<bool>,
    /// Our numbers, and why a claim does not hold or was not tested.
    pub evidence: String,
}

/// A claim's test: whether it holds, and the evidence; `Err` if a number it needs is missing.
type Test = Box<dyn Fn(&Results) -> Result<(bool, String), String>>;

/// The day figures of merit of one table entry.
#[derive(Debug, Clone, Copy)]
struct Metrics {
    cost: f64,
    energy: f64,
    deviation: f64,
}

fn metrics_of(row: &ControllerRow, label: &str) -> Result<Metrics, String> {
    match (row.total_cost, row.energy_kwh, row.flow_deviation_mean) {
        (Some(cost), Some(energy), Some(deviation)) => Ok(Metrics { cost, energy, deviation }),
        _ => Err(format!("{label} did not run")),
    }
}

fn day(r: &Results, label: &str) -> Result<Metrics, String> {
    metrics_of(r.controllers.get(label).ok_or_else(|| format!("{label} is not in the study"))?, label)
}

/// `(label, metrics)` of each of `labels`.
fn days(r: &Results, labels: &[&str]) -> Result<Vec<(String, Metrics)>, String> {
    labels.iter().map(|l| Ok((l.to_string(), day(r, l)?))).collect()
}

/// Total cost of each disrupted run of `name`, with its failure time (min) and the cost over
/// its undisrupted run.
fn disrupted(r: &Results, name: &str) -> Result<Vec<(f64, f64, f64)>, String> {
    let series = r.disruption.controllers.get(name).ok_or_else(|| format!("{name} has no disruption sweep"))?;
    series
        .points
        .iter()
        .map(|p| match (p.row.total_cost, p.relative_to_undisrupted) {
            (Some(c), Some(rel)) => Ok((p.t_fail_min, c, rel)),
            _ => Err(format!("{name} at t_fail = {} min did not run", p.t_fail_min)),
        })
        .collect()
}

/// Whether disrupted `higher` costs more than each of `lower` at every failure time.
fn above_at_every_failure(r: &Results, higher: &str, lower: &[&str]) -> Result<(bool, String), String> {
    let h = disrupted(r, higher)?;
    let mut broken = Vec::new();
    for other in lower {
        for (a, b) in h.iter().zip(&disrupted(r, other)?) {
            if a.1 <= b.1 {
                broken.push(format!("at {} min {higher} {:.2} ≤ {other} {:.2}", a.0, a.1, b.1));
            }
        }
    }
    Ok(verdict(broken, format!("{higher} costs more than {} at all {} failure times", lower.join(", "), h.len())))
}

/// Holds when nothing is `broken`: then the evidence is `fine`, else what broke.
fn verdict(broken: Vec<String>, fine: String) -> (bool, String) {
    if broken.is_empty() { (true, fine) } else { (false, broken.join("; ")) }
}

/// `a` dominates `b`: no worse in energy and flow deviation, better in one.
fn dominates(a: Metrics, b: Metrics) -> bool {
    a.energy <= b.energy && a.deviation <= b.deviation && (a.energy < b.energy || a.deviation < b.deviation)
}

fn list(items: &[(String, f64)], digits: usize) -> String {
    items.iter().map(|(l, v)| format!("{l} {v:.digits$}")).collect::<Vec<_>>().join(", ")
}

fn costs(entries: &[(String, Metrics)]) -> String {
    list(&entries.iter().map(|(l, m)| (l.clone(), m.cost)).collect::<Vec<_>>(), 2)
}

fn extreme(entries: &[(String, Metrics)], key: fn(&Metrics) -> f64, lowest: bool) -> String {
    let pick = entries.iter().min_by(|a, b| {
        let (x, y) = (key(&a.1), key(&b.1));
        if lowest { x.total_cmp(&y) } else { y.total_cmp(&x) }
    });
    pick.map(|(l, _)| l.clone()).unwrap_or_default()
}

/// The costs of a round sweep, `(rounds, cost)`.
fn sweep(points: &[crate::results::SweepPoint], name: &str) -> Result<Vec<(u32, f64)>, String> {
    points
        .iter()
        .map(|p| p.row.total_cost.map(|c| (p.rounds, c)).ok_or_else(|| format!("{name} did not run")))
        .collect()
}

/// Every claim of the paper's section 3, evaluated on `r`.
pub fn evaluate(r: &Results) -> Vec<Claim> {
    definitions(r)
        .into_iter()
        .map(|(id, claim, paper, needs, test)| {
            let missing: Vec<String> = needs
                .iter()
                .filter(|n| !r.runs.iter().any(|run| run.controller == **n && run.available))
                .cloned()
                .collect();
            let (holds, evidence) = if !missing.is_empty() {
                (None, format!("not tested: {} not available in this build", missing.join(", ")))
            } else {
                match test(r) {
                    Ok((true, e)) => (Some(true), e),
                    Ok((false, e)) => (Some(false), format!("does not hold: {e}")),
                    Err(why) => (None, format!("not tested: {why}")),
                }
            };
            Claim { id, claim, paper: paper.to_string(), needs, holds, evidence }
        })
        .collect()
}

type Definition = (String, String, &'static str, Vec<String>, Test);

fn def(id: &str, claim: &str, paper: &'static str, needs: &[&str], test: Test) -> Definition {
    (id.to_string(), claim.to_string(), paper, needs.iter().map(|s| s.to_string()).collect(), test)
}

fn definitions(r: &Results) -> Vec<Definition> {
    let [mpc, dmpc, madrl_c, madrl_p, market] = NEW_APPROACHES;
    let [cp, pp] = CONVENTIONAL;
    let factors = r.study.safety_factors.clone();
    let mut d = vec![
        def(
            "mpc-lowest-cost",
            "MPC has the lowest total cost of the new approaches (MPC, DMPC, both MADRL variants, market).",
            "§3.1, Fig. 6",
            &NEW_APPROACHES,
            Box::new(move |r| {
                let e = days(r, &NEW_APPROACHES)?;
                let best = extreme(&e, |m| m.cost, true);
                Ok((best == mpc, format!("lowest: {best}; total costs {}", costs(&e))))
            }),
        ),
        def(
            "dmpc-close-to-mpc",
            "DMPC costs more than MPC, but only a little (at most 10 % more).",
            "§3.1, Fig. 6",
            &[mpc, dmpc],
            Box::new(move |r| {
                let (a, b) = (day(r, mpc)?.cost, day(r, dmpc)?.cost);
                let ok = b > a && b <= (1.0 + DMPC_MARGIN) * a;
                Ok((ok, format!("DMPC {b:.2} = {:.1} % of MPC {a:.2}", 100.0 * b / a)))
            }),
        ),
        def(
            "madrl-central-highest",
            "Central MADRL has the highest total cost of the new approaches (paper: 140 % of MPC).",
            "§3.1, Fig. 6",
            &NEW_APPROACHES,
            Box::new(move |r| {
                let e = days(r, &NEW_APPROACHES)?;
                let worst = extreme(&e, |m| m.cost, false);
                let share = day(r, madrl_c)?.cost / day(r, mpc)?.cost;
                Ok((worst == madrl_c, format!("highest: {worst}; central MADRL {:.0} % of MPC", 100.0 * share)))
            }),
        ),
        def(
            "madrl-partial-beats-central",
            "Partially observable MADRL has a lower total cost than central MADRL.",
            "§3.1 and §3.2, Fig. 6",
            &[madrl_c, madrl_p],
            Box::new(move |r| {
                let (c, p) = (day(r, madrl_c)?.cost, day(r, madrl_p)?.cost);
                Ok((p < c, format!("partial {p:.2}, central {c:.2}")))
            }),
        ),
        def(
            "model-based-cheapest",
            "The model-based approaches (MPC, DMPC) cost less than MADRL and the market.",
            "§3.2, Fig. 6",
            &NEW_APPROACHES,
            Box::new(|r| {
                let e = days(r, &NEW_APPROACHES)?;
                let (model, other) = e.split_at(2);
                let worst_model = model.iter().map(|m| m.1.cost).fold(f64::MIN, f64::max);
                let best_other = other.iter().map(|m| m.1.cost).fold(f64::MAX, f64::min);
                Ok((worst_model < best_other, format!("total costs {}", costs(&e))))
            }),
        ),
        def(
            "pareto-front",
            "Every new approach but partially observable MADRL lies on the Pareto front of energy and flow \
             deviation; partially observable MADRL is dominated by MPC or DMPC.",
            "§3.1, Fig. 7",
            &NEW_APPROACHES,
            Box::new(move |r| {
                let e = days(r, &NEW_APPROACHES)?;
                let dominated: Vec<&str> = e
                    .iter()
                    .filter(|(_, b)| e.iter().any(|(_, a)| dominates(*a, *b)))
                    .map(|(l, _)| l.as_str())
                    .collect();
                let of = |l: &str| e.iter().find(|(n, _)| n == l).map(|x| x.1);
                let by_model =
                    [mpc, dmpc].iter().any(|x| matches!((of(x), of(madrl_p)), (Some(a), Some(b)) if dominates(a, b)));
                let ok = dominated == [madrl_p] && by_model;
                Ok((
                    ok,
                    format!("dominated: {}", if dominated.is_empty() { "none".into() } else { dominated.join(", ") }),
                ))
            }),
        ),
        def(
            "energy-deviation-extremes",
            "Of the new approaches, central MADRL uses the least energy and has the largest flow deviation; the \
             market the reverse.",
            "§3.1, Fig. 7",
            &NEW_APPROACHES,
            Box::new(move |r| {
                let e = days(r, &NEW_APPROACHES)?;
                let picks = [
                    extreme(&e, |m| m.energy, true),
                    extreme(&e, |m| m.deviation, false),
                    extreme(&e, |m| m.energy, false),
                    extreme(&e, |m| m.deviation, true),
                ];
                let ok = picks == [madrl_c, madrl_c, market, market];
                Ok((
                    ok,
                    format!(
                        "least energy {}, largest deviation {}, most energy {}, least deviation {}",
                        picks[0], picks[1], picks[2], picks[3]
                    ),
                ))
            }),
        ),
        def(
            "constant-vs-proportional",
            "Constant pressure uses more energy than proportional pressure, but has a lower flow deviation (at \
             every safety factor).",
            "§3.1, Fig. 7",
            &[cp, pp],
            Box::new({
                let factors = factors.clone();
                move |r| {
                    let mut broken = Vec::new();
                    for &s in &factors {
                        let (c, p) = (day(r, &conventional_label(cp, s))?, day(r, &conventional_label(pp, s))?);
                        if c.energy <= p.energy {
                            broken.push(format!("S = {s:.1}: energy {:.5} ≤ {:.5} kWh", c.energy, p.energy));
                        }
                        if c.deviation >= p.deviation {
                            broken.push(format!("S = {s:.1}: deviation {:.4} ≥ {:.4} m³/h", c.deviation, p.deviation));
                        }
                    }
                    let (c, p) =
                        (day(r, &conventional_label(cp, factors[0]))?, day(r, &conventional_label(pp, factors[0]))?);
                    let at = format!(
                        "at S = {:.1}: constant {:.5} kWh, {:.4} m³/h; proportional {:.5} kWh, {:.4} m³/h",
                        factors[0], c.energy, c.deviation, p.energy, p.deviation
                    );
                    Ok(verdict(broken, at))
                }
            }),
        ),
        def(
            "safety-factor",
            "Raising the safety factor raises the energy and lowers the flow deviation of both conventional \
             strategies.",
            "§3.1, Fig. 7",
            &[cp, pp],
            Box::new({
                let factors = factors.clone();
                move |r| {
                    let mut broken = Vec::new();
                    for name in [cp, pp] {
                        for w in factors.windows(2) {
                            let (a, b) =
                                (day(r, &conventional_label(name, w[0]))?, day(r, &conventional_label(name, w[1]))?);
                            if b.energy <= a.energy {
                                broken.push(format!(
                                    "{name}: energy falls from {:.5} to {:.5} kWh between S = {:.1} and {:.1}",
                                    a.energy, b.energy, w[0], w[1]
                                ));
                            }
                            if b.deviation >= a.deviation {
                                broken.push(format!(
                                    "{name}: deviation rises from {:.4} to {:.4} m³/h between S = {:.1} and {:.1}",
                                    a.deviation, b.deviation, w[0], w[1]
                                ));
                            }
                        }
                    }
                    Ok(verdict(broken, format!("monotone over S = {factors:?}")))
                }
            }),
        ),
        def(
            "uncontrolled-extreme",
            "Uncontrolled has the lowest flow deviation and the highest energy of the conventional strategies.",
            "§3.1, Fig. 7",
            &["uncontrolled", cp, pp],
            Box::new({
                let factors = factors.clone();
                move |r| {
                    let u = day(r, "uncontrolled")?;
                    let mut others = Vec::new();
                    for name in [cp, pp] {
                        for &s in &factors {
                            let label = conventional_label(name, s);
                            others.push((label.clone(), day(r, &label)?));
                        }
                    }
                    let least = extreme(&others, |m| m.deviation, true);
                    let most = extreme(&others, |m| m.energy, false);
                    let (l, m) = (day(r, &least)?, day(r, &most)?);
                    let ok = u.deviation < l.deviation && u.energy > m.energy;
                    Ok((
                        ok,
                        format!(
                            "uncontrolled {:.5} kWh, {:.5} m³/h; least deviation of the others {least} {:.5} m³/h, \
                             most energy {most} {:.5} kWh",
                            u.energy, u.deviation, l.deviation, m.energy
                        ),
                    ))
                }
            }),
        ),
    ];
    for by in [mpc, market] {
        d.push(def(
            &format!("conventional-dominated-by-{by}"),
            &format!(
                "Without a safety factor (S = 1.0) both conventional strategies are dominated by {by} (it uses less \
                 energy with less flow deviation)."
            ),
            "§3.1, Fig. 7",
            &[cp, pp, by],
            Box::new(move |r| {
                let m = day(r, by)?;
                let mut broken = Vec::new();
                for name in [cp, pp] {
                    let c = day(r, &conventional_label(name, 1.0))?;
                    if !dominates(m, c) {
                        broken.push(format!(
                            "{by} ({:.5} kWh, {:.4} m³/h) does not dominate {name} ({:.5} kWh, {:.4} m³/h)",
                            m.energy, m.deviation, c.energy, c.deviation
                        ));
                    }
                }
                Ok(verdict(broken, format!("{by} ({:.5} kWh, {:.4} m³/h) dominates both", m.energy, m.deviation)))
            }),
        ));
    }
    for name in STARTUP {
        d.push(def(
            &format!("startup-quick-{name}"),
            &format!(
                "On the 30-s start-up, {name} meets each demand quickly (within {:.0} % of it within {QUICK_S} s of \
                 its start).",
                100.0 * SETTLE_TOLERANCE
            ),
            "§3.1, Fig. 8",
            &[name],
            Box::new(move |r| {
                let s = r.startup.get(name).ok_or_else(|| format!("{name} is not in the start-up study"))?;
                let times: Vec<String> = s
                    .valves
                    .iter()
                    .map(|(v, t)| format!("{v} {}", t.settle_s.map_or("never".into(), |t| format!("{t:.1} s"))))
                    .collect();
                let ok = !s.valves.is_empty() && s.valves.values().all(|v| v.settle_s.is_some_and(|t| t <= QUICK_S));
                Ok((ok, format!("settling times: {}", times.join(", "))))
            }),
        ));
    }
    for name in [dmpc, market] {
        d.push(def(
            &format!("startup-idle-pump-{name}"),
            &format!(
                "On the 30-s start-up, under {name} the pump needed last (pump 2) runs before its subsystem demands \
                 (an avoidable loss the paper saw)."
            ),
            "§3.1, Fig. 8",
            &[name],
            Box::new(move |r| {
                let s = r.startup.get(name).ok_or_else(|| format!("{name} is not in the start-up study"))?;
                let (pump, idle) = s
                    .pumps
                    .iter()
                    .filter(|(_, p)| p.needed_from_s.is_some())
                    .max_by(|a, b| a.1.needed_from_s.unwrap_or(0.0).total_cmp(&b.1.needed_from_s.unwrap_or(0.0)))
                    .ok_or("no pump's subsystem demands")?;
                let share = idle.running_share_before;
                Ok((
                    share > RUNS_SHARE,
                    format!(
                        "{pump} is needed from {:.1} s and runs in {:.0} % of the samples before",
                        idle.needed_from_s.unwrap_or(0.0),
                        100.0 * share
                    ),
                ))
            }),
        ));
    }
    d.extend([
        def(
            "dmpc-rounds-fall",
            "DMPC's total cost falls with communication rounds (the most rounds cost less than none).",
            "§3.2, Fig. 9",
            &[dmpc],
            Box::new(move |r| {
                let s = sweep(&r.dmpc_rounds, dmpc)?;
                let (first, last) = (s.first().ok_or("no rounds")?, s.last().ok_or("no rounds")?);
                Ok((last.1 < first.1, format!("{} rounds {:.2}, {} rounds {:.2}", first.0, first.1, last.0, last.1)))
            }),
        ),
        def(
            "dmpc-rounds-minimum",
            "DMPC's total cost is lowest at an intermediate number of rounds (paper: 4) and rises beyond it.",
            "§3.2, Fig. 9",
            &[dmpc],
            Box::new(move |r| {
                let s = sweep(&r.dmpc_rounds, dmpc)?;
                let (k, best) = s
                    .iter()
                    .enumerate()
                    .min_by(|a, b| a.1.1.total_cmp(&b.1.1))
                    .map(|(k, p)| (k, *p))
                    .ok_or("no rounds")?;
                let ok = k > 0 && k + 1 < s.len();
                let all = list(&s.iter().map(|(n, c)| (format!("{n}:"), *c)).collect::<Vec<_>>(), 2);
                Ok((ok, format!("lowest at {} rounds ({:.2}); costs {all}", best.0, best.1)))
            }),
        ),
        def(
            "dmpc-above-mpc",
            "DMPC costs more than MPC at every number of communication rounds.",
            "§3.2, Fig. 9",
            &[mpc, dmpc],
            Box::new(move |r| {
                let m = day(r, mpc)?.cost;
                let s = sweep(&r.dmpc_rounds, dmpc)?;
                let below: Vec<String> =
                    s.iter().filter(|p| p.1 <= m).map(|p| format!("{} rounds {:.2}", p.0, p.1)).collect();
                let ok = below.is_empty();
                Ok((
                    ok,
                    if ok {
                        format!("MPC {m:.2}, DMPC at least {:.2}", s.iter().map(|p| p.1).fold(f64::MAX, f64::min))
                    } else {
                        format!("MPC {m:.2}; DMPC at or below it: {}", below.join(", "))
                    },
                ))
            }),
        ),
        def(
            "bidding-rounds-no-influence",
            "The number of bidding rounds has no influence on the market's total cost (within 1 %).",
            "§3.2",
            &[MARKET.0],
            Box::new(|r| {
                let s = sweep(&r.bidding_rounds, MARKET.0)?;
                let lo = s.iter().map(|p| p.1).fold(f64::MAX, f64::min);
                let hi = s.iter().map(|p| p.1).fold(f64::MIN, f64::max);
                let all = list(&s.iter().map(|(n, c)| (format!("{n}:"), *c)).collect::<Vec<_>>(), 2);
                Ok((hi <= (1.0 + NO_INFLUENCE) * lo, format!("{:.2} % apart; costs {all}", 100.0 * (hi / lo - 1.0))))
            }),
        ),
        def(
            "disruption-raises-cost",
            "The disruption raises the total cost of every approach at every failure time.",
            "§3.3, Fig. 10",
            &NEW_APPROACHES,
            Box::new(|r| {
                let mut broken = Vec::new();
                for name in NEW_APPROACHES {
                    for (t, _, rel) in disrupted(r, name)? {
                        if rel <= 1.0 {
                            broken.push(format!("{name} at {t} min: {rel:.3} of undisrupted"));
                        }
                    }
                }
                Ok(verdict(broken, "every disrupted run costs more than its undisrupted run".into()))
            }),
        ),
        def(
            "disruption-hurts-mpc-more",
            "Under disruption DMPC costs less than MPC at every failure time (central control is hurt more).",
            "§3.3, Fig. 10",
            &[mpc, dmpc],
            Box::new(move |r| above_at_every_failure(r, mpc, &[dmpc])),
        ),
        def(
            "disruption-later-cheaper",
            "The later the failure, the smaller the cost increase: for every approach the latest failure raises the \
             cost less than the earliest.",
            "§3.3, Fig. 10",
            &NEW_APPROACHES,
            Box::new(|r| {
                let mut parts = Vec::new();
                let mut ok = true;
                for name in NEW_APPROACHES {
                    let s = disrupted(r, name)?;
                    let (first, last) = (s.first().ok_or("no failure times")?, s.last().ok_or("no failure times")?);
                    ok &= last.2 < first.2;
                    parts.push(format!("{name} {:.3} at {} min → {:.3} at {} min", first.2, first.0, last.2, last.0));
                }
                Ok((ok, parts.join("; ")))
            }),
        ),
        def(
            "market-most-vulnerable",
            "The market is the most vulnerable: under disruption it costs more than MPC, DMPC and partially \
             observable MADRL at every failure time.",
            "§3.3, Fig. 10",
            &[mpc, dmpc, madrl_p, market],
            Box::new(move |r| above_at_every_failure(r, market, &[mpc, dmpc, madrl_p])),
        ),
        def(
            "disruption-madrl-central-worse",
            "Under disruption central MADRL costs more than partially observable MADRL at every failure time.",
            "§3.3, Fig. 10",
            &[madrl_c, madrl_p],
            Box::new(move |r| above_at_every_failure(r, madrl_c, &[madrl_p])),
        ),
    ]);
    d
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn dominance_needs_one_strict_improvement() {
        let m = |energy, deviation| Metrics { cost: 0.0, energy, deviation };
        assert!(dominates(m(1.0, 1.0), m(1.0, 2.0)));
        assert!(!dominates(m(1.0, 1.0), m(1.0, 1.0)));
        assert!(!dominates(m(0.5, 3.0), m(1.0, 2.0)));
    }

    #[test]
    fn a_verdict_names_what_broke() {
        assert_eq!(verdict(vec![], "fine".into()), (true, "fine".to_string()));
        assert_eq!(verdict(vec!["a".into(), "b".into()], "fine".into()), (false, "a; b".to_string()));
    }
}
