//! The message bus: every piece of information that crosses agents goes through it, and is
//! counted (messages and bytes, per sender and in total).
//!
//! [`Transport`] is the interface; [`Bus`] is the in-process implementation — deterministic,
//! seeded — and a network transport between separate processes will implement the same trait.
//! The bus enforces a [`Topology`] (who may talk to whom: a message that breaks it is an error)
//! and applies [`Disruption`]s: partitions of the agents into groups from a time, optionally
//! healed later, and impairments — message loss with a probability and a fixed or random delay —
//! on all or some links.

use std::cmp::Reverse;
use std::collections::{BinaryHeap, HashMap};

use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// The address of the central control unit (central MPC, a central MADRL policy); no component
/// of a network may take it as its id.
pub const CENTRAL: &str = hydraulics::network::CENTRAL_UNIT_ID;

/// One message.
#[derive(Debug, Clone, PartialEq)]
pub struct Message {
    pub from: String,
    pub to: String,
    pub topic: String,
    pub payload: Vec<u8>,
    /// Send time (s).
    pub sent_at: f64,
}

impl Message {
    /// Size on the wire as counted (bytes): topic and payload.
    pub fn size(&self) -> usize {
        self.topic.len() + self.payload.len()
    }
}

/// Numbers as a payload: little-endian f64s.
pub fn encode_values(values: &[f64]) -> Vec<u8> {
    values.iter().flat_map(|v| v.to_le_bytes()).collect()
}

/// The numbers of a payload made by [`encode_values`]; `None` if its length is not a multiple of 8.
pub fn decode_values(payload: &[u8]) -> Option<Vec<f64>> {
    payload
        .len()
        .is_multiple_of(8)
        .then(|| payload.chunks_exact(8).map(|c| f64::from_le_bytes(c.try_into().expect("chunks of 8"))).collect())
}

/// A message the bus refuses.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum BusError {
    #[error("unknown address '{0}' (agents are addressed by component id, the central unit as \"central\")")]
    UnknownAddress(String),
    #[error("'{from}' may not send to '{to}' under the {topology} topology")]
    NotAllowed { from: String, to: String, topology: &'static str },
}

/// How agents exchange messages: the in-process [`Bus`] implements it, and so may a network
/// transport.
pub trait Transport {
    /// Send a message now. It may be lost or delayed by a disruption; breaking the topology is
    /// an error.
    fn send(&mut self, from: &str, to: &str, topic: &str, payload: Vec<u8>) -> Result<(), BusError>;
    /// The messages for `to` that have arrived by now, in order of arrival.
    fn receive(&mut self, to: &str) -> Vec<Message>;
    /// The bus time (s).
    fn now(&self) -> f64;
}

/// Who may talk to whom.
#[derive(Debug, Clone, PartialEq)]
pub enum Topology {
    /// Every agent with every agent and with the central unit (DMPC, centralised MADRL).
    AllToAll,
    /// Only hydraulic neighbours (the market): `allowed[i][j]` for agents i, j.
    Neighbours { allowed: Vec<Vec<bool>> },
    /// Only between an agent and the central unit (central MPC).
    Central,
}

impl Topology {
    /// Hydraulic neighbours only (see [`Agents::neighbours`](crate::Agents::neighbours)).
    pub fn hydraulic_neighbours(network: &hydraulics::Network, agents: &crate::Agents) -> Self {
        let mut allowed = agents.neighbours(network);
        // the central unit's row and column: nobody
        for row in &mut allowed {
            row.push(false);
        }
        allowed.push(vec![false; agents.len() + 1]);
        Topology::Neighbours { allowed }
    }

    pub fn name(&self) -> &'static str {
        match self {
            Topology::AllToAll => "all-to-all",
            Topology::Neighbours { .. } => "neighbours",
            Topology::Central => "central",
        }
    }
}

/// A disruption of the communication, from `from` (s) until `until` (s, healed) or the end.
#[derive(Debug, Clone, PartialEq)]
pub struct Disruption {
    pub from: f64,
    pub until: Option<f64>,
    pub kind: DisruptionKind,
}

#[derive(Debug, Clone, PartialEq)]
pub enum DisruptionKind {
    /// The addresses split into groups that cannot reach each other. An address in no group
    /// belongs to the first; the central unit too unless listed.
    Partition { groups: Vec<Vec<String>> },
    /// Each message on the affected links is lost with `loss` probability, and otherwise arrives
    /// after `delay` plus U(0, `jitter`) seconds. `links`: pairs of addresses (either direction);
    /// empty for every link.
    Impairment { loss: f64, delay: f64, jitter: f64, links: Vec<(String, String)> },
}

impl Disruption {
    fn active(&self, t: f64) -> bool {
        t >= self.from && self.until.is_none_or(|u| t < u)
    }
}

/// Counts of the bus, per address (sent by it) and in total.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct BusStats {
    /// Messages and bytes sent by each address (index as in [`Bus::addresses`]).
    pub sent: Vec<u64>,
    pub sent_bytes: Vec<u64>,
    /// Messages handed to their recipient.
    pub delivered: u64,
    /// Messages sent and lost to a disruption (an impairment's loss, a partition): loss, which
    /// a controller must live with.
    pub dropped: u64,
    /// Sends refused because they break the topology or name an unknown address; never sent,
    /// so in neither `sent` nor `dropped`. A controller that breaks its own rules shows up here.
    pub refused: u64,
}

impl BusStats {
    pub fn messages(&self) -> u64 {
        self.sent.iter().sum()
    }

    pub fn bytes(&self) -> u64 {
        self.sent_bytes.iter().sum()
    }
}

/// A disruption with its addresses resolved to indices.
#[derive(Debug, Clone)]
struct Resolved {
    disruption: Disruption,
    /// Partition: group of each address.
    group: Vec<usize>,
    /// Impairment: which pairs it affects (`None`: all).
    pairs: Option<Vec<(usize, usize)>>,
}

/// Time as integer nanoseconds, so that arrivals order exactly.
fn nanos(t: f64) -> u64 {
    (t.max(0.0) * 1e9).round() as u64
}

/// The in-process bus.
#[derive(Debug, Clone)]
pub struct Bus {
    addresses: Vec<String>,
    index: HashMap<String, usize>,
    topology: Topology,
    disruptions: Vec<Resolved>,
    rng: ChaCha8Rng,
    now: f64,
    sequence: u64,
    /// (arrival, sequence, message)
    in_flight: BinaryHeap<Reverse<(u64, u64, usize)>>,
    /// Messages under way: (sender, recipient, message).
    slots: Vec<Option<(usize, usize, Message)>>,
    free: Vec<usize>,
    /// Per address, the messages that have arrived and wait for `receive`, in order of arrival
    /// (each with its arrival in ns and its sender): one pass over the arrivals serves every
    /// recipient.
    arrived: Vec<Vec<(u64, usize, Message)>>,
    stats: BusStats,
}

/// A disruption that names an address the bus does not know.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("disruption {index}: unknown address '{address}'")]
pub struct DisruptionError {
    pub index: usize,
    pub address: String,
}

impl Bus {
    /// A bus between the agents with ids `agent_ids` and the central unit.
    pub fn new(
        agent_ids: &[String],
        topology: Topology,
        disruptions: &[Disruption],
        seed: u64,
    ) -> Result<Self, DisruptionError> {
        let mut addresses = agent_ids.to_vec();
        addresses.push(CENTRAL.to_string());
        let index: HashMap<String, usize> = addresses.iter().enumerate().map(|(i, a)| (a.clone(), i)).collect();
        let lookup = |k: usize, a: &str| {
            index.get(a).copied().ok_or_else(|| DisruptionError { index: k, address: a.to_string() })
        };
        let mut resolved = Vec::new();
        for (k, d) in disruptions.iter().enumerate() {
            let mut r = Resolved { disruption: d.clone(), group: vec![0; addresses.len()], pairs: None };
            match &d.kind {
                DisruptionKind::Partition { groups } => {
                    for (g, members) in groups.iter().enumerate() {
                        for m in members {
                            r.group[lookup(k, m)?] = g;
                        }
                    }
                }
                DisruptionKind::Impairment { links, .. } if !links.is_empty() => {
                    let mut pairs = Vec::new();
                    for (a, b) in links {
                        pairs.push((lookup(k, a)?, lookup(k, b)?));
                    }
                    r.pairs = Some(pairs);
                }
                DisruptionKind::Impairment { .. } => {}
            }
            resolved.push(r);
        }
        let n = addresses.len();
        Ok(Bus {
            addresses,
            index,
            topology,
            disruptions: resolved,
            rng: ChaCha8Rng::seed_from_u64(seed),
            now: 0.0,
            sequence: 0,
            in_flight: BinaryHeap::new(),
            slots: Vec::new(),
            free: Vec::new(),
            arrived: vec![Vec::new(); n],
            stats: BusStats { sent: vec![0; n], sent_bytes: vec![0; n], delivered: 0, dropped: 0, refused: 0 },
        })
    }

    /// Addresses: the agents in their order, then [`CENTRAL`].
    pub fn addresses(&self) -> &[String] {
        &self.addresses
    }

    pub fn stats(&self) -> &BusStats {
        &self.stats
    }

    /// Move the bus clock to `now` (s); it never goes back.
    pub fn set_time(&mut self, now: f64) {
        self.now = self.now.max(now);
    }

    /// Whether addresses `a` and `b` are in the same group of every partition active at `t`.
    fn reachable(&self, a: usize, b: usize, t: f64) -> bool {
        self.disruptions.iter().all(|r| {
            !(matches!(r.disruption.kind, DisruptionKind::Partition { .. }) && r.disruption.active(t))
                || r.group[a] == r.group[b]
        })
    }

    fn allowed(&self, a: usize, b: usize) -> bool {
        let central = self.addresses.len() - 1;
        match &self.topology {
            Topology::AllToAll => true,
            Topology::Central => (a == central) != (b == central),
            Topology::Neighbours { allowed } => a != central && b != central && allowed[a][b],
        }
    }
}

impl Transport for Bus {
    fn send(&mut self, from: &str, to: &str, topic: &str, payload: Vec<u8>) -> Result<(), BusError> {
        let (a, b) = match (self.index.get(from), self.index.get(to)) {
            (Some(&a), Some(&b)) => (a, b),
            (None, _) | (_, None) => {
                self.stats.refused += 1;
                let unknown = if self.index.contains_key(from) { to } else { from };
                return Err(BusError::UnknownAddress(unknown.to_string()));
            }
        };
        if a == b || !self.allowed(a, b) {
            self.stats.refused += 1;
            return Err(BusError::NotAllowed { from: from.into(), to: to.into(), topology: self.topology.name() });
        }
        let message = Message { from: from.into(), to: to.into(), topic: topic.into(), payload, sent_at: self.now };
        self.stats.sent[a] += 1;
        self.stats.sent_bytes[a] += message.size() as u64;
        let mut arrival = self.now;
        for r in &self.disruptions {
            let DisruptionKind::Impairment { loss, delay, jitter, .. } = r.disruption.kind else { continue };
            let on_link = r.pairs.as_ref().is_none_or(|p| p.iter().any(|&(x, y)| (x, y) == (a, b) || (x, y) == (b, a)));
            if !(r.disruption.active(self.now) && on_link) {
                continue;
            }
            // Draw both numbers always, so that one link's fate does not shift another's.
            let (u_loss, u_jitter): (f64, f64) = (self.rng.random(), self.rng.random());
            if u_loss < loss {
                self.stats.dropped += 1;
                return Ok(());
            }
            arrival += delay + jitter * u_jitter;
        }
        if !self.reachable(a, b, self.now) {
            self.stats.dropped += 1;
            return Ok(());
        }
        let slot = match self.free.pop() {
            Some(s) => {
                self.slots[s] = Some((a, b, message));
                s
            }
            None => {
                self.slots.push(Some((a, b, message)));
                self.slots.len() - 1
            }
        };
        self.sequence += 1;
        self.in_flight.push(Reverse((nanos(arrival), self.sequence, slot)));
        Ok(())
    }

    fn receive(&mut self, to: &str) -> Vec<Message> {
        let Some(&b) = self.index.get(to) else { return Vec::new() };
        let now = nanos(self.now);
        while let Some(&Reverse((arrival, _, slot))) = self.in_flight.peek() {
            if arrival > now {
                break;
            }
            self.in_flight.pop();
            let (sender, recipient, message) = self.slots[slot].take().expect("in flight");
            self.free.push(slot);
            self.arrived[recipient].push((arrival, sender, message));
        }
        let mut arrived = std::mem::take(&mut self.arrived[b]);
        let mut due = Vec::with_capacity(arrived.len());
        for (arrival, a, message) in arrived.drain(..) {
            // A partition that started while the message was under way stops it too.
            if self.reachable(a, b, arrival as f64 * 1e-9) {
                self.stats.delivered += 1;
                due.push(message);
            } else {
                self.stats.dropped += 1;
            }
        }
        self.arrived[b] = arrived;
        due
    }

    fn now(&self) -> f64 {
        self.now
    }
}

/// A transport that carries nothing: for code that must not communicate (e.g. the controller
/// inside a central unit, which talks through its unit).
#[derive(Debug, Clone, Copy, Default)]
pub struct NoTransport;

impl Transport for NoTransport {
    fn send(&mut self, from: &str, to: &str, _topic: &str, _payload: Vec<u8>) -> Result<(), BusError> {
        Err(BusError::NotAllowed { from: from.into(), to: to.into(), topology: "none" })
    }

    fn receive(&mut self, _to: &str) -> Vec<Message> {
        Vec::new()
    }

    fn now(&self) -> f64 {
        0.0
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn ids() -> Vec<String> {
        ["pump1", "valve1", "pump2", "valve4"].iter().map(|s| s.to_string()).collect()
    }

    fn partition(at: f64, heal: f64) -> Disruption {
        Disruption {
            from: at,
            until: Some(heal),
            kind: DisruptionKind::Partition {
                groups: vec![vec!["pump1".into(), "valve1".into()], vec!["pump2".into(), "valve4".into()]],
            },
        }
    }

    #[test]
    fn nothing_crosses_a_partition_and_everything_does_again_after_it_heals() {
        let mut bus = Bus::new(&ids(), Topology::AllToAll, &[partition(10.0, 20.0)], 1).unwrap();
        let mut got = Vec::new();
        for step in 0..60 {
            let t = step as f64 * 0.5;
            bus.set_time(t);
            bus.send("valve1", "valve4", "value", encode_values(&[t])).unwrap();
            bus.send("valve1", "pump1", "value", encode_values(&[t])).unwrap();
            for m in bus.receive("valve4") {
                got.push(decode_values(&m.payload).unwrap()[0]);
            }
            assert_eq!(bus.receive("pump1").len(), 1, "inside a group, always delivered");
        }
        let expected: Vec<f64> = (0..60).map(|s| s as f64 * 0.5).filter(|&t| !(10.0..20.0).contains(&t)).collect();
        assert_eq!(got, expected);
        assert_eq!(bus.stats().dropped, 20);
        assert_eq!(bus.stats().sent[0..2].iter().sum::<u64>(), 120);
    }

    #[test]
    fn a_message_under_way_when_the_partition_starts_is_lost() {
        let delay = Disruption {
            from: 0.0,
            until: None,
            kind: DisruptionKind::Impairment { loss: 0.0, delay: 1.0, jitter: 0.0, links: vec![] },
        };
        let mut bus = Bus::new(&ids(), Topology::AllToAll, &[delay, partition(10.5, 100.0)], 1).unwrap();
        bus.set_time(10.0);
        bus.send("valve1", "valve4", "x", vec![1]).unwrap();
        bus.send("valve1", "pump1", "x", vec![1]).unwrap();
        bus.set_time(10.9);
        assert!(bus.receive("pump1").is_empty(), "delayed by 1 s");
        bus.set_time(11.0);
        assert_eq!(bus.receive("pump1").len(), 1);
        assert!(bus.receive("valve4").is_empty(), "cut while under way");
    }

    #[test]
    fn loss_rate_matches_its_probability_and_delay_holds_messages_back() {
        let p = 0.2;
        let d = Disruption {
            from: 0.0,
            until: None,
            kind: DisruptionKind::Impairment { loss: p, delay: 0.05, jitter: 0.1, links: vec![] },
        };
        let mut bus = Bus::new(&ids(), Topology::AllToAll, &[d], 42).unwrap();
        let n = 10_000;
        let mut delivered = 0usize;
        for k in 0..n {
            let t = k as f64 * 0.01;
            bus.set_time(t);
            bus.send("pump1", "pump2", "x", vec![0; 8]).unwrap();
            for m in bus.receive("pump2") {
                let age = t - m.sent_at;
                assert!((0.05 - 1e-9..=0.15 + 0.01).contains(&age), "arrived after {age} s");
                delivered += 1;
            }
        }
        bus.set_time(1e6);
        delivered += bus.receive("pump2").len();
        let fraction = delivered as f64 / n as f64;
        let sigma = (p * (1.0 - p) / n as f64).sqrt();
        assert!((fraction - (1.0 - p)).abs() < 3.0 * sigma, "delivered {fraction}");
        assert_eq!(bus.stats().delivered as usize + bus.stats().dropped as usize, n);
    }

    #[test]
    fn hydraulic_neighbours_allow_pump1_valve1_but_not_pump1_valve4() {
        let net = hydraulics::booster_station();
        let agents = crate::Agents::from_network(&net, &crate::CostWeights::default());
        let ids: Vec<String> = agents.list.iter().map(|a| a.id.clone()).collect();
        let mut bus = Bus::new(&ids, Topology::hydraulic_neighbours(&net, &agents), &[], 0).unwrap();
        assert!(bus.send("pump1", "valve1", "offer", vec![]).is_ok());
        assert!(bus.send("valve4", "pump2", "bid", vec![]).is_ok());
        assert!(bus.send("pump1", "valve4", "offer", vec![]).is_err());
        assert!(bus.send("pump1", CENTRAL, "offer", vec![]).is_err());
    }

    #[test]
    fn the_topology_is_enforced() {
        let mut central = Bus::new(&ids(), Topology::Central, &[], 0).unwrap();
        assert!(central.send("pump1", CENTRAL, "obs", vec![]).is_ok());
        assert!(central.send(CENTRAL, "valve4", "cmd", vec![]).is_ok());
        let e = central.send("pump1", "valve1", "x", vec![]).unwrap_err();
        assert!(e.to_string().contains("central"), "{e}");
        let mut allowed = vec![vec![false; 4]; 4];
        allowed[0][1] = true;
        allowed[1][0] = true;
        let mut market = Bus::new(&ids(), Topology::Neighbours { allowed }, &[], 0).unwrap();
        assert!(market.send("pump1", "valve1", "offer", vec![]).is_ok());
        assert!(matches!(market.send("pump1", "valve4", "offer", vec![]), Err(BusError::NotAllowed { .. })));
        assert!(matches!(market.send("pump1", CENTRAL, "x", vec![]), Err(BusError::NotAllowed { .. })));
        assert!(matches!(market.send("nobody", "pump1", "x", vec![]), Err(BusError::UnknownAddress(_))));
        assert_eq!(market.stats().messages(), 1, "refused messages are not counted as sent");
        assert_eq!(market.stats().refused, 3);
    }

    #[test]
    fn a_send_outside_the_topology_is_refused_and_counted_and_one_across_a_partition_is_dropped() {
        // pump1 may talk to valve1 and pump2 only; from 10 s {pump1, valve1} | {pump2, valve4}
        let mut allowed = vec![vec![false; 4]; 4];
        for (a, b) in [(0, 1), (0, 2)] {
            (allowed[a][b], allowed[b][a]) = (true, true);
        }
        let mut bus = Bus::new(&ids(), Topology::Neighbours { allowed }, &[partition(10.0, 20.0)], 0).unwrap();
        let refused = |bus: &mut Bus, from: &str, to: &str| bus.send(from, to, "x", vec![1, 2]).is_err();
        assert!(refused(&mut bus, "pump1", "valve4"), "not a neighbour");
        assert!(refused(&mut bus, "valve1", "pump2"), "not a neighbour");
        assert!(refused(&mut bus, "pump1", "pump1"), "to itself");
        assert!(refused(&mut bus, "pump1", "nobody"), "unknown");
        assert!(refused(&mut bus, CENTRAL, "pump1"), "the central unit is no neighbour");
        assert!(bus.receive("valve4").is_empty() && bus.receive("pump2").is_empty() && bus.receive("pump1").is_empty());
        let s = bus.stats().clone();
        assert_eq!((s.refused, s.messages(), s.bytes(), s.delivered, s.dropped), (5, 0, 0, 0, 0));
        // allowed by the topology but cut by the partition: sent and lost, not refused
        bus.set_time(10.0);
        bus.send("pump1", "pump2", "x", vec![1, 2]).unwrap();
        bus.send("pump1", "valve1", "x", vec![1, 2]).unwrap();
        assert!(bus.receive("pump2").is_empty());
        assert_eq!(bus.receive("valve1").len(), 1);
        let s = bus.stats();
        assert_eq!((s.refused, s.messages(), s.delivered, s.dropped), (5, 2, 1, 1));
    }

    #[test]
    fn same_seed_same_fate() {
        let d = Disruption {
            from: 0.0,
            until: None,
            kind: DisruptionKind::Impairment { loss: 0.5, delay: 0.0, jitter: 0.0, links: vec![] },
        };
        let fate = |seed| {
            let mut bus = Bus::new(&ids(), Topology::AllToAll, std::slice::from_ref(&d), seed).unwrap();
            (0..200)
                .map(|k| {
                    bus.set_time(k as f64);
                    bus.send("pump1", "valve1", "x", vec![]).unwrap();
                    bus.receive("valve1").len()
                })
                .collect::<Vec<_>>()
        };
        assert_eq!(fate(3), fate(3));
        assert_ne!(fate(3), fate(4));
    }
}
