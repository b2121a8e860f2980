//! The qualitative findings of the paper's section 3, each checked against our numbers: "paper
//! claim → our result", a view of [`Results`]. A claim holds (`holds: true`), does not hold
//! (`false`, with the numbers that break it), or is not tested (`null`) when a number it needs
//! is missing — a controller not available, a run that did not happen, a sweep with too few
//! points, two sweeps at different failure times, a number that is not finite. A claim with no
//! data is never true. Its evidence gives the numbers either way. Thresholds that make "a
//! little" or "quickly" testable are part of the claim's text. A claim about one of the booster
//! station's pumps is not tested on another plant ([`booster_station_only`]).

use crate::results::{Claim, ControllerRow, NOT_APPLICABLE, Results, SETTLE_TOLERANCE, StartupRow, SweepPoint};
use crate::study::{CONVENTIONAL, MARKET, NEW_APPROACHES, STARTUP, UNCONTROLLED, conventional_label};

/// "A little" above MPC (Fig. 6): at most 10 % more.
const DMPC_MARGIN: f64 = 0.10;
/// "Quickly" (Fig. 8): every valve's settling time at most this (s).
const QUICK_S: f64 = 3.0;
/// "No influence" (§3.2): the bidding rounds change the market's cost by at most 1 %.
const NO_INFLUENCE: f64 = 0.01;
/// The pump that the start-up needs last "runs before it is needed" in more than half of the
/// samples before its subsystem demands.
const RUNS_SHARE: f64 = 0.5;

/// A claim's test: whether it holds, and the evidence; `Err` if a number it needs is missing.
type Test = Box<dyn Fn(&Results) -> Result<(bool, String), String>>;

/// The day figures of merit of one table entry.
#[derive(Debug, Clone, Copy)]
struct Metrics {
    cost: f64,
    energy: f64,
    deviation: f64,
}

/// `v` if it is a finite number; `what` names it in the error.
fn finite(v: Option<f64>, what: impl Fn() -> String) -> Result<f64, String> {
    match v {
        Some(v) if v.is_finite() => Ok(v),
        Some(v) => Err(format!("{} is {v}", what())),
        None => Err(format!("{} did not run", what())),
    }
}

fn metrics_of(row: &ControllerRow, label: &str) -> Result<Metrics, String> {
    Ok(Metrics {
        cost: finite(row.total_cost, || format!("{label}'s total cost"))?,
        energy: finite(row.energy_kwh, || format!("{label}'s energy"))?,
        deviation: finite(row.flow_deviation_mean, || format!("{label}'s flow deviation"))?,
    })
}

fn day(r: &Results, label: &str) -> Result<Metrics, String> {
    metrics_of(r.controllers.get(label).ok_or_else(|| format!("{label} is not in the study"))?, label)
}

/// `(label, metrics)` of each of `labels`.
fn days(r: &Results, labels: &[&str]) -> Result<Vec<(String, Metrics)>, String> {
    labels.iter().map(|l| Ok((l.to_string(), day(r, l)?))).collect()
}

/// One disrupted run: its failure time (min), total cost, and total cost over the same
/// controller's undisrupted run.
#[derive(Debug, Clone, Copy)]
struct Hit {
    t_fail_min: f64,
    cost: f64,
    relative: f64,
}

/// The disrupted runs of `name`, by failure time; an error if there are none or one did not run.
fn disrupted(r: &Results, name: &str) -> Result<Vec<Hit>, String> {
    let series = r.disruption.controllers.get(name).ok_or_else(|| format!("{name} has no disruption sweep"))?;
    if series.points.is_empty() {
        return Err(format!("{name}'s disruption sweep has no failure times"));
    }
    let mut hits = series
        .points
        .iter()
        .map(|p| {
            let at = || format!("{name} at t_fail = {} min", p.t_fail_min);
            Ok(Hit {
                t_fail_min: p.t_fail_min,
                cost: finite(p.row.total_cost, at)?,
                relative: finite(p.relative_to_undisrupted, || format!("{} over undisrupted", at()))?,
            })
        })
        .collect::<Result<Vec<Hit>, String>>()?;
    hits.sort_by(|a, b| a.t_fail_min.total_cmp(&b.t_fail_min));
    Ok(hits)
}

/// Whether disrupted `higher` costs more than each of `lower` at every failure time, compared
/// at equal failure times; an error if the sweeps were not run at the same failure times.
fn above_at_every_failure(r: &Results, higher: &str, lower: &[&str]) -> Result<(bool, String), String> {
    let h = disrupted(r, higher)?;
    let times = |s: &[Hit]| s.iter().map(|p| p.t_fail_min).collect::<Vec<f64>>();
    let mut broken = Vec::new();
    for other in lower {
        let o = disrupted(r, other)?;
        if times(&h) != times(&o) {
            return Err(format!(
                "{higher} and {other} were disrupted at different failure times ({:?} and {:?} min)",
                times(&h),
                times(&o)
            ));
        }
        for (a, b) in h.iter().zip(&o) {
            if a.cost <= b.cost {
                broken.push(format!("at {} min {higher} {:.2} ≤ {other} {:.2}", a.t_fail_min, a.cost, b.cost));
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

/// The costs of a round sweep, `(rounds, cost)` by rounds; an error if it has fewer than `least`
/// points or one did not run.
fn sweep(points: &[SweepPoint], name: &str, least: usize) -> Result<Vec<(u32, f64)>, String> {
    if points.len() < least {
        return Err(format!("{name}'s round sweep has {} points, {least} needed", points.len()));
    }
    let mut s = points
        .iter()
        .map(|p| Ok((p.rounds, finite(p.row.total_cost, || format!("{name} with {} rounds", p.rounds))?)))
        .collect::<Result<Vec<(u32, f64)>, String>>()?;
    s.sort_by_key(|p| p.0);
    Ok(s)
}

/// The safety factors of the study; an error if it has fewer than `least`.
fn safety_factors(r: &Results, least: usize) -> Result<Vec<f64>, String> {
    let f = &r.study.safety_factors;
    if f.len() < least {
        return Err(format!("the study has {} safety factors, {least} needed", f.len()));
    }
    Ok(f.clone())
}

/// The start-up row of `name`; an error if it did not run.
fn startup<'a>(r: &'a Results, name: &str) -> Result<&'a StartupRow, String> {
    let s = r.startup.get(name).ok_or_else(|| format!("{name} is not in the start-up study"))?;
    if !s.row.available {
        return Err(format!("{name}'s start-up did not run"));
    }
    Ok(s)
}

/// Every claim of the paper's section 3, evaluated on `r`.
pub fn evaluate(r: &Results) -> Vec<Claim> {
    definitions()
        .into_iter()
        .map(|(id, claim, paper, needs, test)| {
            let missing: Vec<&String> =
                needs.iter().filter(|n| !r.runs.iter().any(|run| run.controller == **n && run.available)).collect();
            let not_applicable = |n: &&String| {
                r.runs.iter().any(|run| {
                    run.controller == **n && run.reason.as_deref().is_some_and(|why| why.starts_with(NOT_APPLICABLE))
                })
            };
            let (inapplicable, unavailable): (Vec<&String>, Vec<&String>) =
                missing.iter().partition(|n| not_applicable(n));
            let join = |names: &[&String]| names.iter().map(|n| n.as_str()).collect::<Vec<_>>().join(", ");
            let mut why = Vec::new();
            if !inapplicable.is_empty() {
                why.push(format!(
                    "{} not applicable to plant '{}' (the day table says why)",
                    join(&inapplicable),
                    r.plant.name
                ));
            }
            if !unavailable.is_empty() {
                why.push(format!("{} not available in this build", join(&unavailable)));
            }
            let (holds, evidence) = if !why.is_empty() {
                (None, format!("not tested: {}", why.join("; ")))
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

/// `d`, tested on the booster station alone: on another plant it is not tested, the evidence
/// naming the booster station's pump the claim is about (`pump`) and the plant's own pumps.
fn booster_station_only(d: Definition, pump: &'static str) -> Definition {
    let (id, claim, paper, needs, test) = d;
    let only: Test = Box::new(move |r| {
        if r.plant.booster_station {
            return test(r);
        }
        let pumps: Vec<&str> = r.plant.pumps.iter().map(|p| p.id.as_str()).collect();
        Err(format!(
            "the claim is about the booster station's {pump}; the plant is '{}' (pumps: {})",
            r.plant.name,
            pumps.join(", ")
        ))
    });
    (id, claim, paper, needs, only)
}

fn definitions() -> Vec<Definition> {
    let [mpc, dmpc, madrl_c, madrl_p, market] = NEW_APPROACHES;
    let [cp, pp] = CONVENTIONAL;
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
            Box::new(move |r| {
                let factors = safety_factors(r, 1)?;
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
            }),
        ),
        def(
            "safety-factor",
            "Raising the safety factor raises the energy and lowers the flow deviation of both conventional \
             strategies.",
            "§3.1, Fig. 7",
            &[cp, pp],
            Box::new(move |r| {
                let factors = safety_factors(r, 2)?;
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
            }),
        ),
        def(
            "uncontrolled-extreme",
            "Uncontrolled has the lowest flow deviation and the highest energy of the conventional strategies.",
            "§3.1, Fig. 7",
            &[UNCONTROLLED, cp, pp],
            Box::new(move |r| {
                let factors = safety_factors(r, 1)?;
                let u = day(r, UNCONTROLLED)?;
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
                "On the 30-s start-up, {name} meets each demand quickly (its flow within {:.0} % of it, to stay, \
                 within {QUICK_S} s of its start).",
                100.0 * SETTLE_TOLERANCE
            ),
            "§3.1, Fig. 8",
            &[name],
            Box::new(move |r| {
                let s = startup(r, name)?;
                if s.valves.is_empty() {
                    return Err(format!("no valve demands in {name}'s start-up"));
                }
                let times: Vec<String> = s
                    .valves
                    .iter()
                    .map(|(v, t)| format!("{v} {}", t.settle_s.map_or("never".into(), |t| format!("{t:.1} s"))))
                    .collect();
                let ok = s.valves.values().all(|v| v.settle_s.is_some_and(|t| t <= QUICK_S));
                Ok((ok, format!("settling times: {}", times.join(", "))))
            }),
        ));
    }
    for name in [dmpc, market] {
        d.push(booster_station_only(
            def(
                &format!("startup-idle-pump-{name}"),
                &format!(
                    "On the booster station's 30-s start-up, under {name} the pump needed last (pump 2) runs before \
                 its subsystem demands (an avoidable loss the paper saw)."
                ),
                "§3.1, Fig. 8",
                &[name],
                Box::new(move |r| {
                    let s = startup(r, name)?;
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
            ),
            "pump 2",
        ));
    }
    d.extend([
        def(
            "dmpc-rounds-fall",
            "DMPC's total cost falls with communication rounds (the most rounds cost less than none).",
            "§3.2, Fig. 9",
            &[dmpc],
            Box::new(move |r| {
                let s = sweep(&r.dmpc_rounds, dmpc, 2)?;
                let (first, last) = (s[0], s[s.len() - 1]);
                Ok((last.1 < first.1, format!("{} rounds {:.2}, {} rounds {:.2}", first.0, first.1, last.0, last.1)))
            }),
        ),
        def(
            "dmpc-rounds-minimum",
            "DMPC's total cost is lowest at an intermediate number of rounds (paper: 4) and rises beyond it.",
            "§3.2, Fig. 9",
            &[dmpc],
            Box::new(move |r| {
                let s = sweep(&r.dmpc_rounds, dmpc, 3)?;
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
                let s = sweep(&r.dmpc_rounds, dmpc, 1)?;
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
                let s = sweep(&r.bidding_rounds, MARKET.0, 2)?;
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
                    for p in disrupted(r, name)? {
                        if p.relative <= 1.0 {
                            broken.push(format!("{name} at {} min: {:.3} of undisrupted", p.t_fail_min, p.relative));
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
                    if s.len() < 2 {
                        return Err(format!("{name}'s disruption sweep has one failure time, 2 needed"));
                    }
                    let (first, last) = (s[0], s[s.len() - 1]);
                    ok &= last.relative < first.relative;
                    parts.push(format!(
                        "{name} {:.3} at {} min → {:.3} at {} min",
                        first.relative, first.t_fail_min, last.relative, last.t_fail_min
                    ));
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
    use crate::results::{DisruptionPoint, not_run, synthetic};
    use crate::study::{DMPC, MPC};

    type Change<'a> = &'a dyn Fn(&mut Results);

    fn claim(r: &Results, id: &str) -> Claim {
        evaluate(r).into_iter().find(|c| c.id == id).unwrap_or_else(|| panic!("no claim {id}"))
    }

    /// `id` holds on the made-up study, does not hold after each of `fails`, and is not tested
    /// after each of `missing`.
    fn check(id: &str, fails: &[Change], missing: &[Change]) {
        let c = claim(&synthetic(), id);
        assert_eq!(c.holds, Some(true), "{id} on the made-up study: {}", c.evidence);
        for (k, change) in fails.iter().enumerate() {
            let mut r = synthetic();
            change(&mut r);
            let c = claim(&r, id);
            assert_eq!(c.holds, Some(false), "{id}, failing change {k}: {}", c.evidence);
            assert!(c.evidence.starts_with("does not hold: "), "{id}, failing change {k}: {}", c.evidence);
        }
        for (k, change) in missing.iter().enumerate() {
            let mut r = synthetic();
            change(&mut r);
            let c = claim(&r, id);
            assert_eq!(c.holds, None, "{id}, missing data {k}: {}", c.evidence);
            assert!(c.evidence.starts_with("not tested: "), "{id}, missing data {k}: {}", c.evidence);
        }
    }

    /// The day table entry `label`.
    fn day_row<'a>(r: &'a mut Results, label: &str) -> &'a mut ControllerRow {
        r.controllers.get_mut(label).unwrap_or_else(|| panic!("no {label}"))
    }

    /// `label` as a run that did not happen (its other runs still count as available).
    fn not_ran(r: &mut Results, label: &str) {
        let c = day_row(r, label);
        *c = not_run(c);
    }

    fn set_cost(r: &mut Results, label: &str, v: f64) {
        day_row(r, label).total_cost = Some(v);
    }

    fn set_energy(r: &mut Results, label: &str, v: f64) {
        day_row(r, label).energy_kwh = Some(v);
    }

    fn set_deviation(r: &mut Results, label: &str, v: f64) {
        day_row(r, label).flow_deviation_mean = Some(v);
    }

    fn cp(s: f64) -> String {
        conventional_label(CONVENTIONAL[0], s)
    }

    fn pp(s: f64) -> String {
        conventional_label(CONVENTIONAL[1], s)
    }

    fn startup_row<'a>(r: &'a mut Results, name: &str) -> &'a mut StartupRow {
        r.startup.get_mut(name).unwrap()
    }

    fn points<'a>(r: &'a mut Results, name: &str) -> &'a mut Vec<DisruptionPoint> {
        &mut r.disruption.controllers.get_mut(name).unwrap().points
    }

    /// `name`'s disrupted total cost at `t_fail_min`, with its ratios.
    fn set_disrupted(r: &mut Results, name: &str, t_fail_min: f64, cost: f64) {
        let series = r.disruption.controllers.get_mut(name).unwrap();
        let base = series.undisrupted.total_cost.unwrap();
        let p = series.points.iter_mut().find(|p| p.t_fail_min == t_fail_min).unwrap();
        p.row.total_cost = Some(cost);
        p.relative_to_undisrupted = Some(cost / base);
    }

    fn set_round_cost(points: &mut [SweepPoint], rounds: u32, cost: f64) {
        points.iter_mut().find(|p| p.rounds == rounds).unwrap().row.total_cost = Some(cost);
    }

    /// Every claim, each checked by its test below.
    const TESTED: [&str; 26] = [
        "mpc-lowest-cost",
        "dmpc-close-to-mpc",
        "madrl-central-highest",
        "madrl-partial-beats-central",
        "model-based-cheapest",
        "pareto-front",
        "energy-deviation-extremes",
        "constant-vs-proportional",
        "safety-factor",
        "uncontrolled-extreme",
        "conventional-dominated-by-mpc",
        "conventional-dominated-by-market",
        "startup-quick-dmpc",
        "startup-quick-madrl-partial",
        "startup-quick-market",
        "startup-idle-pump-dmpc",
        "startup-idle-pump-market",
        "dmpc-rounds-fall",
        "dmpc-rounds-minimum",
        "dmpc-above-mpc",
        "bidding-rounds-no-influence",
        "disruption-raises-cost",
        "disruption-hurts-mpc-more",
        "disruption-later-cheaper",
        "market-most-vulnerable",
        "disruption-madrl-central-worse",
    ];

    #[test]
    fn every_claim_holds_on_the_made_up_study_and_has_a_test() {
        let claims = evaluate(&synthetic());
        let ids: Vec<&str> = claims.iter().map(|c| c.id.as_str()).collect();
        assert_eq!(ids, TESTED);
        for c in &claims {
            assert_eq!(c.holds, Some(true), "{}: {}", c.id, c.evidence);
        }
    }

    #[test]
    fn a_claim_whose_controller_is_not_available_is_not_tested() {
        let mut r = synthetic();
        r.runs.iter_mut().filter(|run| run.controller == MARKET.0).for_each(|run| run.available = false);
        for c in evaluate(&r) {
            if c.needs.iter().any(|n| n == MARKET.0) {
                assert_eq!(c.holds, None, "{}", c.id);
                assert_eq!(c.evidence, "not tested: market not available in this build", "{}", c.id);
            } else {
                assert_eq!(c.holds, Some(true), "{}: {}", c.id, c.evidence);
            }
        }
    }

    #[test]
    fn a_claim_whose_controller_does_not_apply_is_not_tested_with_the_reason() {
        let mut r = synthetic();
        let why = format!("{NOT_APPLICABLE}the network is meshed");
        for run in r.runs.iter_mut().filter(|run| run.controller == MARKET.0) {
            (run.available, run.reason) = (false, Some(why.clone()));
        }
        let c = claim(&r, "bidding-rounds-no-influence");
        assert_eq!(c.holds, None);
        assert_eq!(c.evidence, "not tested: market not applicable to plant 'made-up' (the day table says why)");
    }

    #[test]
    fn the_claims_about_the_booster_stations_pumps_are_not_tested_on_another_plant() {
        let mut r = synthetic();
        r.plant.booster_station = false;
        r.plant.name = "building_2x2".into();
        for c in evaluate(&r) {
            if c.id.starts_with("startup-idle-pump-") {
                assert_eq!(c.holds, None, "{}", c.id);
                assert_eq!(
                    c.evidence,
                    "not tested: the claim is about the booster station's pump 2; the plant is 'building_2x2' (pumps: )"
                );
            } else {
                assert_eq!(c.holds, Some(true), "{}: {}", c.id, c.evidence);
            }
        }
    }

    #[test]
    fn mpc_lowest_cost() {
        check(
            "mpc-lowest-cost",
            &[&|r| set_cost(r, "dmpc", 49.0)],
            &[&|r| not_ran(r, "market"), &|r| _ = r.controllers.remove(MPC), &|r| {
                set_cost(r, "madrl-partial", f64::NAN)
            }],
        );
    }

    #[test]
    fn dmpc_close_to_mpc() {
        check(
            "dmpc-close-to-mpc",
            &[&|r| set_cost(r, "dmpc", 55.5), &|r| set_cost(r, "dmpc", 49.0)],
            &[&|r| not_ran(r, "dmpc"), &|r| not_ran(r, MPC)],
        );
    }

    #[test]
    fn madrl_central_highest() {
        check("madrl-central-highest", &[&|r| set_cost(r, "market", 75.0)], &[&|r| not_ran(r, "madrl-partial")]);
    }

    #[test]
    fn madrl_partial_beats_central() {
        check(
            "madrl-partial-beats-central",
            &[&|r| set_cost(r, "madrl-partial", 71.0), &|r| set_cost(r, "madrl-partial", 70.0)],
            &[&|r| not_ran(r, "madrl-central")],
        );
    }

    #[test]
    fn model_based_cheapest() {
        check(
            "model-based-cheapest",
            &[&|r| set_cost(r, "dmpc", 61.0), &|r| set_cost(r, "market", 52.0)],
            &[&|r| not_ran(r, "dmpc")],
        );
    }

    #[test]
    fn pareto_front() {
        check(
            "pareto-front",
            // the market dominated by DMPC (0.016 kWh, 0.018 m³/h); partial MADRL on the front
            &[&|r| set_deviation(r, "market", 0.019), &|r| set_energy(r, "madrl-partial", 0.012)],
            &[&|r| not_ran(r, "market"), &|r| set_energy(r, "mpc", f64::INFINITY)],
        );
    }

    #[test]
    fn energy_deviation_extremes() {
        check(
            "energy-deviation-extremes",
            &[
                &|r| set_energy(r, "market", 0.009),
                &|r| set_deviation(r, "dmpc", 0.06),
                &|r| set_energy(r, "madrl-partial", 0.021),
                &|r| set_deviation(r, "mpc", 0.005),
            ],
            &[&|r| not_ran(r, "madrl-central")],
        );
    }

    #[test]
    fn constant_vs_proportional() {
        check(
            "constant-vs-proportional",
            &[&|r| set_energy(r, &pp(1.2), 0.033), &|r| set_deviation(r, &cp(1.5), 0.030)],
            &[&|r| not_ran(r, &pp(1.5)), &|r| r.study.safety_factors.clear()],
        );
    }

    #[test]
    fn safety_factor() {
        check(
            "safety-factor",
            &[&|r| set_energy(r, &cp(1.5), 0.031), &|r| set_deviation(r, &pp(1.2), 0.032)],
            &[&|r| r.study.safety_factors = vec![1.0], &|r| not_ran(r, &cp(1.2))],
        );
    }

    #[test]
    fn uncontrolled_extreme() {
        check(
            "uncontrolled-extreme",
            &[&|r| set_energy(r, UNCONTROLLED, 0.034), &|r| set_deviation(r, UNCONTROLLED, 0.028)],
            &[&|r| not_ran(r, UNCONTROLLED), &|r| r.study.safety_factors.clear()],
        );
    }

    #[test]
    fn conventional_dominated_by_mpc() {
        check(
            "conventional-dominated-by-mpc",
            &[&|r| set_energy(r, &cp(1.0), 0.014), &|r| set_deviation(r, &pp(1.0), 0.019)],
            &[&|r| not_ran(r, &pp(1.0)), &|r| _ = r.controllers.remove(&cp(1.0))],
        );
    }

    #[test]
    fn conventional_dominated_by_market() {
        check(
            "conventional-dominated-by-market",
            &[&|r| set_deviation(r, &pp(1.0), 0.009), &|r| set_energy(r, "market", 0.031)],
            &[&|r| not_ran(r, "market")],
        );
    }

    #[test]
    fn startup_quick() {
        for name in STARTUP {
            let settle = |valve: &'static str, t: Option<f64>| {
                move |r: &mut Results| startup_row(r, name).valves.get_mut(valve).unwrap().settle_s = t
            };
            check(
                &format!("startup-quick-{name}"),
                &[&settle("valve5", Some(3.5)), &settle("valve3", None)],
                &[
                    &|r| startup_row(r, name).valves.clear(),
                    &|r| startup_row(r, name).row = not_run(&startup_row(r, name).row),
                    &|r| _ = r.startup.remove(name),
                ],
            );
        }
    }

    #[test]
    fn startup_idle_pump() {
        for name in [DMPC.0, MARKET.0] {
            let share = |v: f64| {
                move |r: &mut Results| startup_row(r, name).pumps.get_mut("pump2").unwrap().running_share_before = v
            };
            check(
                &format!("startup-idle-pump-{name}"),
                &[&share(0.4), &share(RUNS_SHARE)],
                &[&|r| startup_row(r, name).pumps.clear(), &|r| {
                    startup_row(r, name).row = not_run(&startup_row(r, name).row)
                }],
            );
        }
    }

    #[test]
    fn dmpc_rounds_fall() {
        check(
            "dmpc-rounds-fall",
            &[&|r| set_round_cost(&mut r.dmpc_rounds, 9, 95.0)],
            &[&|r| r.dmpc_rounds.truncate(1), &|r| r.dmpc_rounds[1].row = not_run(&r.dmpc_rounds[1].row)],
        );
    }

    #[test]
    fn dmpc_rounds_minimum() {
        check(
            "dmpc-rounds-minimum",
            &[&|r| set_round_cost(&mut r.dmpc_rounds, 9, 50.5), &|r| set_round_cost(&mut r.dmpc_rounds, 0, 50.5)],
            &[&|r| r.dmpc_rounds.truncate(2)],
        );
    }

    #[test]
    fn round_sweeps_are_read_by_rounds() {
        let mut r = synthetic();
        r.dmpc_rounds.reverse();
        r.bidding_rounds.reverse();
        for id in ["dmpc-rounds-fall", "dmpc-rounds-minimum", "dmpc-above-mpc", "bidding-rounds-no-influence"] {
            let c = claim(&r, id);
            assert_eq!(c.holds, Some(true), "{id}: {}", c.evidence);
        }
    }

    #[test]
    fn dmpc_above_mpc() {
        check(
            "dmpc-above-mpc",
            &[&|r| set_round_cost(&mut r.dmpc_rounds, 4, 50.0)],
            &[&|r| r.dmpc_rounds.clear(), &|r| not_ran(r, MPC)],
        );
    }

    #[test]
    fn bidding_rounds_no_influence() {
        check(
            "bidding-rounds-no-influence",
            &[&|r| set_round_cost(&mut r.bidding_rounds, 5, 61.0)],
            &[&|r| r.bidding_rounds.truncate(1), &|r| r.bidding_rounds.clear()],
        );
    }

    #[test]
    fn disruption_raises_cost() {
        check(
            "disruption-raises-cost",
            &[&|r| set_disrupted(r, "dmpc", 10.0, 51.0), &|r| set_disrupted(r, "market", 1.0, 60.0)],
            &[
                &|r| points(r, "market").clear(),
                &|r| points(r, "mpc")[1].row = not_run(&points(r, "mpc")[1].row),
                &|r| points(r, "mpc")[1].relative_to_undisrupted = None,
            ],
        );
    }

    #[test]
    fn disruption_hurts_mpc_more() {
        check(
            "disruption-hurts-mpc-more",
            &[&|r| set_disrupted(r, "mpc", 5.0, 60.0)],
            &[&|r| points(r, "dmpc").truncate(2), &|r| points(r, "dmpc")[2].t_fail_min = 12.0, &|r| {
                points(r, "mpc").clear()
            }],
        );
    }

    #[test]
    fn disruption_later_cheaper() {
        check(
            "disruption-later-cheaper",
            &[&|r| set_disrupted(r, "market", 10.0, 105.0)],
            &[&|r| points(r, "dmpc").truncate(1), &|r| points(r, "dmpc").clear()],
        );
    }

    #[test]
    fn disruption_sweeps_are_compared_by_failure_time() {
        let mut r = synthetic();
        for name in NEW_APPROACHES {
            points(&mut r, name).reverse();
        }
        for id in ["disruption-hurts-mpc-more", "disruption-later-cheaper", "market-most-vulnerable"] {
            let c = claim(&r, id);
            assert_eq!(c.holds, Some(true), "{id}: {}", c.evidence);
        }
    }

    #[test]
    fn market_most_vulnerable() {
        check(
            "market-most-vulnerable",
            &[&|r| set_disrupted(r, "market", 1.0, 79.0), &|r| set_disrupted(r, "market", 10.0, 68.0)],
            &[&|r| points(r, "madrl-partial")[0].t_fail_min = 2.0],
        );
    }

    #[test]
    fn disruption_madrl_central_worse() {
        check(
            "disruption-madrl-central-worse",
            &[&|r| set_disrupted(r, "madrl-central", 10.0, 68.0)],
            &[&|r| points(r, "madrl-partial")[2].row = not_run(&points(r, "madrl-partial")[2].row)],
        );
    }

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
