//! The comparison harness: every node head and every link flow at every time, against the
//! reference, with issue #18's tolerance.
//!
//! A value agrees when |candidate − reference| ≤ max(r · |reference|, floor), with r = 1e-3 and
//! the floor 1e-3 m for heads and 1e-3 of the largest |flow| of the reference at that time for
//! flows. Nodes and links are matched by id (the candidate may order them differently or hold
//! more); times are matched by position and must be equal to 1e-6 s.

use std::fmt;

/// Times, ids, heads and flows of one run — EPANET's or fluidmas's — in fluidmas's units.
/// `heads_m[t][i]` is node `node_ids[i]`'s head at `times_s[t]`, likewise the flows.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Trajectory {
    /// Hydraulic times (s).
    pub times_s: Vec<f64>,
    /// Node ids.
    pub node_ids: Vec<String>,
    /// Link ids.
    pub link_ids: Vec<String>,
    /// Piezometric head H (m) per time, per node.
    pub heads_m: Vec<Vec<f64>>,
    /// Flow Q (m³/h) per time, per link.
    pub flows_m3h: Vec<Vec<f64>>,
}

impl Trajectory {
    /// The trajectory cut to its first `times` times (all of it when it has fewer).
    pub fn first(&self, times: usize) -> Trajectory {
        let times = times.min(self.times_s.len());
        Trajectory {
            times_s: self.times_s[..times].to_vec(),
            node_ids: self.node_ids.clone(),
            link_ids: self.link_ids.clone(),
            heads_m: self.heads_m[..times.min(self.heads_m.len())].to_vec(),
            flows_m3h: self.flows_m3h[..times.min(self.flows_m3h.len())].to_vec(),
        }
    }
}

/// The tolerance of a comparison.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Tolerance {
    /// Relative difference allowed, r.
    pub relative: f64,
    /// Absolute floor of a head difference (m).
    pub head_floor_m: f64,
    /// Absolute floor of a flow difference, as a fraction of the largest |flow| at that time.
    pub flow_floor_fraction: f64,
}

impl Tolerance {
    /// Issue #18's: 1e-3 relative, floors 1e-3 m and 1e-3 of the largest flow.
    pub const ISSUE_18: Tolerance = Tolerance { relative: 1e-3, head_floor_m: 1e-3, flow_floor_fraction: 1e-3 };
}

impl Default for Tolerance {
    fn default() -> Tolerance {
        Tolerance::ISSUE_18
    }
}

/// What a difference is of.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Quantity {
    /// A node's head (m).
    Head,
    /// A link's flow (m³/h).
    Flow,
}

/// One compared value.
#[derive(Debug, Clone, PartialEq)]
pub struct Difference {
    /// Head or flow.
    pub quantity: Quantity,
    /// The node's or link's id.
    pub id: String,
    /// The time (s).
    pub time_s: f64,
    /// The reference's value.
    pub reference: f64,
    /// The candidate's value.
    pub candidate: f64,
    /// The difference allowed there.
    pub allowed: f64,
}

impl Difference {
    /// |candidate − reference| / allowed: at most 1 where the value agrees (infinite for NaN).
    pub fn excess(&self) -> f64 {
        let excess = (self.candidate - self.reference).abs() / self.allowed;
        if excess.is_nan() { f64::INFINITY } else { excess }
    }
}

impl fmt::Display for Difference {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let (what, unit) = match self.quantity {
            Quantity::Head => ("head of node", "m"),
            Quantity::Flow => ("flow of link", "m³/h"),
        };
        write!(
            f,
            "{what} {} at t = {} s: reference {:.6} {unit}, candidate {:.6} {unit}, difference {:.3e} = {:.3} × allowed {:.3e}",
            self.id,
            self.time_s,
            self.reference,
            self.candidate,
            self.candidate - self.reference,
            self.excess(),
            self.allowed
        )
    }
}

/// A difference in shape: what could not be compared.
#[derive(Debug, Clone, PartialEq)]
pub enum ShapeMismatch {
    /// A reference node the candidate does not have.
    MissingNode(String),
    /// A reference link the candidate does not have.
    MissingLink(String),
    /// The first time that differs; values are compared only before it.
    Time { index: usize, reference_s: Option<f64>, candidate_s: Option<f64> },
}

impl fmt::Display for ShapeMismatch {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let time = |t: &Option<f64>| t.map_or("none".to_string(), |t| format!("{t} s"));
        match self {
            ShapeMismatch::MissingNode(id) => write!(f, "node {id} is missing from the candidate"),
            ShapeMismatch::MissingLink(id) => write!(f, "link {id} is missing from the candidate"),
            ShapeMismatch::Time { index, reference_s, candidate_s } => write!(
                f,
                "time {index} differs: reference {}, candidate {} (later times not compared)",
                time(reference_s),
                time(candidate_s)
            ),
        }
    }
}

/// The outcome of [`compare`].
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Comparison {
    /// How many times were compared.
    pub times_compared: usize,
    /// How many values (heads and flows) were compared.
    pub values_compared: usize,
    /// How many of them exceed the tolerance.
    pub failures: usize,
    /// The head with the largest [`Difference::excess`].
    pub worst_head: Option<Difference>,
    /// The flow with the largest [`Difference::excess`].
    pub worst_flow: Option<Difference>,
    /// What could not be compared.
    pub shape: Vec<ShapeMismatch>,
}

impl Comparison {
    /// Every value within the tolerance and nothing left uncompared.
    pub fn passed(&self) -> bool {
        self.failures == 0 && self.shape.is_empty()
    }
}

impl fmt::Display for Comparison {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let verdict = if self.passed() { "agrees" } else { "DISAGREES" };
        writeln!(
            f,
            "{verdict}: {} times, {} values, {} outside the tolerance",
            self.times_compared, self.values_compared, self.failures
        )?;
        for worst in [&self.worst_head, &self.worst_flow].into_iter().flatten() {
            writeln!(f, "  worst {worst}")?;
        }
        for mismatch in &self.shape {
            writeln!(f, "  {mismatch}")?;
        }
        Ok(())
    }
}

/// Compares every head and flow of `candidate` with `reference` at every common time.
pub fn compare(reference: &Trajectory, candidate: &Trajectory, tolerance: Tolerance) -> Comparison {
    let mut comparison = Comparison::default();
    let node_map = match_ids(&reference.node_ids, &candidate.node_ids, ShapeMismatch::MissingNode, &mut comparison);
    let link_map = match_ids(&reference.link_ids, &candidate.link_ids, ShapeMismatch::MissingLink, &mut comparison);
    let times = common_times(reference, candidate, &mut comparison);
    for t in 0..times {
        let time_s = reference.times_s[t];
        let largest_flow = reference.flows_m3h[t].iter().fold(0.0_f64, |m, q| m.max(q.abs()));
        let head_floor = tolerance.head_floor_m;
        let flow_floor = tolerance.flow_floor_fraction * largest_flow;
        let mut check = |quantity, id: &String, reference: f64, candidate: f64, floor: f64| {
            let allowed = (tolerance.relative * reference.abs()).max(floor);
            let difference = Difference { quantity, id: id.clone(), time_s, reference, candidate, allowed };
            comparison.values_compared += 1;
            if difference.excess() > 1.0 {
                comparison.failures += 1;
            }
            let worst = match quantity {
                Quantity::Head => &mut comparison.worst_head,
                Quantity::Flow => &mut comparison.worst_flow,
            };
            if worst.as_ref().is_none_or(|w| difference.excess() > w.excess()) {
                *worst = Some(difference);
            }
        };
        for (i, j) in node_map.iter().enumerate().filter_map(|(i, j)| j.map(|j| (i, j))) {
            let value = candidate.heads_m[t].get(j).copied().unwrap_or(f64::NAN);
            check(Quantity::Head, &reference.node_ids[i], reference.heads_m[t][i], value, head_floor);
        }
        for (i, j) in link_map.iter().enumerate().filter_map(|(i, j)| j.map(|j| (i, j))) {
            let value = candidate.flows_m3h[t].get(j).copied().unwrap_or(f64::NAN);
            check(Quantity::Flow, &reference.link_ids[i], reference.flows_m3h[t][i], value, flow_floor);
        }
        comparison.times_compared += 1;
    }
    comparison
}

/// For each reference id, its index among the candidate's; a missing one is recorded.
fn match_ids(
    reference: &[String],
    candidate: &[String],
    missing: fn(String) -> ShapeMismatch,
    comparison: &mut Comparison,
) -> Vec<Option<usize>> {
    let index: std::collections::HashMap<&str, usize> =
        candidate.iter().enumerate().map(|(j, id)| (id.as_str(), j)).collect();
    reference
        .iter()
        .map(|id| {
            let found = index.get(id.as_str()).copied();
            if found.is_none() {
                comparison.shape.push(missing(id.clone()));
            }
            found
        })
        .collect()
}

/// How many leading times agree (to 1e-6 s) and hold values on both sides; the first one that
/// does not is recorded.
fn common_times(reference: &Trajectory, candidate: &Trajectory, comparison: &mut Comparison) -> usize {
    let has_values = |run: &Trajectory, t: usize| t < run.heads_m.len() && t < run.flows_m3h.len();
    let longest = reference.times_s.len().max(candidate.times_s.len());
    for t in 0..longest {
        let (r, c) = (reference.times_s.get(t).copied(), candidate.times_s.get(t).copied());
        let same = matches!((r, c), (Some(r), Some(c)) if (r - c).abs() <= 1e-6);
        if !same || !has_values(reference, t) || !has_values(candidate, t) {
            comparison.shape.push(ShapeMismatch::Time { index: t, reference_s: r, candidate_s: c });
            return t;
        }
    }
    longest
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Two nodes, two links, two times.
    fn reference() -> Trajectory {
        Trajectory {
            times_s: vec![0.0, 3600.0],
            node_ids: vec!["J1".into(), "T1".into()],
            link_ids: vec!["P1".into(), "PU1".into()],
            heads_m: vec![vec![100.0, 0.2], vec![99.0, 0.5]],
            flows_m3h: vec![vec![50.0, 0.01], vec![40.0, 0.0]],
        }
    }

    #[test]
    fn identical_runs_agree_exactly() {
        let comparison = compare(&reference(), &reference(), Tolerance::ISSUE_18);
        assert!(comparison.passed(), "{comparison}");
        assert_eq!((comparison.times_compared, comparison.values_compared), (2, 8));
        assert_eq!(comparison.worst_head.map(|w| w.excess()), Some(0.0));
    }

    #[test]
    fn a_head_off_by_twice_the_relative_tolerance_fails_and_is_named() {
        let mut candidate = reference();
        candidate.heads_m[1][0] = 99.0 * (1.0 + 2e-3);
        let comparison = compare(&reference(), &candidate, Tolerance::ISSUE_18);
        assert!(!comparison.passed());
        assert_eq!(comparison.failures, 1);
        let worst = comparison.worst_head.clone().expect("a head was compared");
        assert_eq!((worst.id.as_str(), worst.time_s, worst.quantity), ("J1", 3600.0, Quantity::Head));
        assert!((worst.excess() - 2.0).abs() < 1e-9, "{}", worst.excess());
        assert!(comparison.to_string().contains("head of node J1 at t = 3600 s"), "{comparison}");
    }

    #[test]
    fn half_the_tolerance_passes() {
        let mut candidate = reference();
        candidate.heads_m[0][0] = 100.0 * (1.0 - 0.5e-3);
        candidate.flows_m3h[0][0] = 50.0 * (1.0 + 0.5e-3);
        let comparison = compare(&reference(), &candidate, Tolerance::ISSUE_18);
        assert!(comparison.passed(), "{comparison}");
        assert!((comparison.worst_flow.expect("flows compared").excess() - 0.5).abs() < 1e-9);
    }

    #[test]
    fn floors_for_small_heads_and_small_flows() {
        let mut candidate = reference();
        // T1's head 0.2 m: 1e-3 relative is 2e-4 m, the floor 1e-3 m allows 9e-4 m.
        candidate.heads_m[0][1] = 0.2 + 9e-4;
        // PU1's flow 0.01 m³/h at t = 0: the floor is 1e-3 · 50 = 0.05 m³/h.
        candidate.flows_m3h[0][1] = 0.01 + 0.049;
        assert!(compare(&reference(), &candidate, Tolerance::ISSUE_18).passed());
        candidate.flows_m3h[0][1] = 0.01 + 0.051;
        let comparison = compare(&reference(), &candidate, Tolerance::ISSUE_18);
        assert_eq!(comparison.failures, 1);
        assert_eq!(comparison.worst_flow.map(|w| w.id), Some("PU1".to_string()));
    }

    #[test]
    fn ids_are_matched_not_positions_and_extra_candidate_items_are_ignored() {
        let mut candidate = reference();
        candidate.node_ids = vec!["T1".into(), "J1".into(), "extra".into()];
        candidate.heads_m = vec![vec![0.2, 100.0, 7.0], vec![0.5, 99.0, 7.0]];
        assert!(compare(&reference(), &candidate, Tolerance::ISSUE_18).passed());
    }

    #[test]
    fn missing_items_nan_and_differing_times_fail() {
        let mut candidate = reference();
        candidate.link_ids[1] = "renamed".into();
        candidate.heads_m[0][0] = f64::NAN;
        candidate.times_s[1] = 1800.0;
        let comparison = compare(&reference(), &candidate, Tolerance::ISSUE_18);
        assert!(!comparison.passed());
        assert_eq!(comparison.times_compared, 1);
        assert_eq!(comparison.failures, 1, "the NaN head");
        assert_eq!(comparison.worst_head.map(|w| w.excess()), Some(f64::INFINITY));
        assert_eq!(
            comparison.shape,
            vec![
                ShapeMismatch::MissingLink("PU1".into()),
                ShapeMismatch::Time { index: 1, reference_s: Some(3600.0), candidate_s: Some(1800.0) }
            ]
        );
        let shorter = reference().first(1);
        let comparison = compare(&reference(), &shorter, Tolerance::ISSUE_18);
        assert_eq!(
            comparison.shape,
            vec![ShapeMismatch::Time { index: 1, reference_s: Some(3600.0), candidate_s: None }]
        );
    }

    #[test]
    fn the_snapshot_at_t0_compares_alone() {
        let mut candidate = reference();
        candidate.flows_m3h[1][0] = 0.0;
        assert!(!compare(&reference(), &candidate, Tolerance::ISSUE_18).passed());
        assert!(compare(&reference().first(1), &candidate.first(1), Tolerance::ISSUE_18).passed());
    }
}
