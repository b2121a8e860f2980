//! One market agent's logic ([`crate::AgentLogic`]): a valve that buys, a pump that sells (and
//! buys upstream). It owns only its own agent's state — its measured operating point, its
//! demand, what it sold, earned, bought and spent this negotiation, the offer curves it holds —
//! and learns of the others only through the messages of the [`Schedule`]'s rounds:
//!
//! | topic | from → to | payload (f64s) |
//! |---|---|---|
//! | `request` | buyer → seller, or pump → its upstream neighbour | negotiation, the flows asked for (m³/h) |
//! | `offers` | seller → asker | negotiation, then (flow m³/h, price) per offer |
//! | `accept` | buyer → seller | negotiation, flow (m³/h), price |
//! | `stale` | pump → a pump holding its offer curve | negotiation |
//!
//! A message of another negotiation than the present one (one delayed past its period) is
//! dropped unread.

use std::sync::Arc;

use agents::bus::{decode_values, encode_values};
use agents::{Action, AgentKind, Message};
use hydraulics::Pump;

use super::schedule::{Purpose, Schedule, Slot};
use super::{LogRow, MET, MarketParams, NO_FLOW, Offer, PriceLadder, best_offer};
use crate::{AgentLogic, Decision, Outgoing, Sensors};

const REQUEST: &str = "request";
const OFFERS: &str = "offers";
const ACCEPT: &str = "accept";
const STALE: &str = "stale";

/// What every agent knows of the market from the plant's structure: the agents' ids and kinds
/// and the round schedule. Nothing in it changes during a run.
#[derive(Debug)]
pub struct Plan {
    pub ids: Vec<String>,
    pub kinds: Vec<AgentKind>,
    pub schedule: Schedule,
    pub params: MarketParams,
}

/// A pump agent's own data sheet.
#[derive(Debug, Clone)]
pub struct PumpSelf {
    pub pump: Pump,
    /// Largest flow it would offer: its flow at n_max against no head (m³/h).
    pub q_max: f64,
    /// Whether it is a member of a parallel set (another pump joins the same two nodes).
    pub in_parallel_set: bool,
}

impl PumpSelf {
    /// The pump's curves, and its flow at n_max against no head: the larger root Q of
    /// α1 Q² + α2 n Q + α3 n² = 0 at n = n_max (m³/h); `in_parallel_set` as the plant's
    /// structure says.
    pub fn new(pump: &Pump, in_parallel_set: bool) -> Self {
        let [a1, a2, a3] = pump.alpha;
        let n = pump.speed_max;
        let q_max = (-a2 * n - ((a2 * n).powi(2) - 4.0 * a1 * a3 * n * n).sqrt()) / (2.0 * a1);
        PumpSelf { pump: pump.clone(), q_max, in_parallel_set }
    }
}

/// The buyer's side of its turn.
#[derive(Debug, Clone)]
struct Buying {
    remaining: f64,
    budget: f64,
    offers: Vec<(usize, Offer)>,
}

/// A pump answering an ask.
#[derive(Debug, Clone)]
struct Serving {
    ask: usize,
    to: String,
    /// The flows it prices (m³/h): its levels and those asked for that it can deliver.
    flows: Vec<f64>,
    /// The offers of its upstream neighbours its own asks brought.
    gathered: Vec<(usize, Offer)>,
    /// Whether it asks for its upstream neighbours' curves (it holds none that is current).
    fetch: bool,
}

/// One agent's market logic.
#[derive(Debug, Clone)]
pub struct MarketAgent {
    me: usize,
    plan: Arc<Plan>,
    /// λ_valve of a valve.
    weight: f64,
    pump: Option<PumpSelf>,
    /// A pump's flow levels j · Q_max / n_offers (m³/h), j = 1 … n_offers; none for a valve.
    levels: Vec<f64>,
    next_round: f64,
    /// Whether this period negotiates.
    negotiating: bool,
    /// Negotiations so far (the present one's number).
    round: u64,
    time: f64,
    demand: f64,
    /// Its operating point at the negotiation's start: (Q m³/h, Δp bar).
    operating: (f64, f64),
    sold: f64,
    earned: f64,
    bought: f64,
    spent: f64,
    /// Its upstream neighbours' offer curves as last asked for; `None` until asked, and again
    /// once one of them, or a pump upstream of it, sells.
    curves: Option<Vec<(usize, Offer)>>,
    /// The pumps that asked for its curve since they last heard it went stale.
    holders: Vec<usize>,
    /// It sold, or its curves went stale, and the holders of its curve are yet to hear.
    stale_due: bool,
    buying: Option<Buying>,
    serving: Option<Serving>,
    /// This negotiation's rows of the log (offers seen, purchases made), each with its round.
    rows: Vec<(usize, LogRow)>,
}

impl MarketAgent {
    pub(super) fn new(me: usize, plan: Arc<Plan>, weight: f64, pump: Option<PumpSelf>) -> Self {
        let levels = match &pump {
            Some(p) => {
                let n = plan.params.n_offers.max(1);
                (1..=n).map(|j| j as f64 * p.q_max / n as f64).collect()
            }
            None => Vec::new(),
        };
        MarketAgent {
            me,
            plan,
            weight,
            pump,
            levels,
            next_round: 0.0,
            negotiating: false,
            round: 0,
            time: 0.0,
            demand: 0.0,
            operating: (0.0, 0.0),
            sold: 0.0,
            earned: 0.0,
            bought: 0.0,
            spent: 0.0,
            curves: None,
            holders: Vec::new(),
            stale_due: false,
            buying: None,
            serving: None,
            rows: Vec::new(),
        }
    }

    /// Whether this period negotiated.
    pub fn negotiated(&self) -> bool {
        self.negotiating
    }

    /// Flow guarantees sold and bought this negotiation (m³/h), and what it paid.
    pub fn sold(&self) -> f64 {
        self.sold
    }

    pub fn bought(&self) -> f64 {
        self.bought
    }

    pub fn spent(&self) -> f64 {
        self.spent
    }

    /// This negotiation's log rows, each with the round that wrote it (in the order written).
    pub fn rows(&self) -> &[(usize, LogRow)] {
        &self.rows
    }

    /// The slot of round `round` and its bidding round (1, 2, …).
    fn slot(&self, round: usize) -> (Slot, usize) {
        let slots = &self.plan.schedule.slots;
        (slots[round % slots.len()], round / slots.len() + 1)
    }

    fn logs(&self) -> bool {
        let every = self.plan.params.log.every;
        every > 0 && (self.round - 1).is_multiple_of(every)
    }

    fn message(&self, to: &str, topic: &str, values: &[f64]) -> Outgoing {
        let mut v = Vec::with_capacity(values.len() + 1);
        v.push(self.round as f64);
        v.extend_from_slice(values);
        Outgoing { to: to.to_string(), topic: topic.to_string(), payload: encode_values(&v) }
    }

    /// The values of `m`, the negotiation's number first, if it is `topic` of this negotiation
    /// (the values after the number are `[1..]`).
    fn of_now(&self, m: &Message, topic: &str) -> Option<Vec<f64>> {
        let v = decode_values(&m.payload)?;
        (m.topic == topic && v.first() == Some(&(self.round as f64))).then_some(v)
    }

    /// Individual cost b_ind = d_power · P_est of delivering `total` (m³/h) in all, by the
    /// rule-based estimate from its operating point; `None` where its curves give no speed for
    /// the pressure needed.
    fn individual_cost(&self, total: f64) -> Option<f64> {
        let me = self.pump.as_ref()?;
        let p = &me.pump;
        let [a1, a2, a3] = p.alpha;
        let (q, dp) = self.operating;
        // The pressure the offered total needs: on the system curve l_est = Δp/Q² through the
        // measured operating point (Eq. 5); without one (a stopped pump, or one against closed
        // valves) the curve is unknown, and the pump assumes it must keep its present pressure.
        let known = q >= NO_FLOW;
        let needed = if known { dp.max(0.0) / (q * q) * total * total } else { dp.max(0.0) };
        // α3 n² + α2 Q n + α1 Q² = needed
        let (b, c) = (a2 * total, a1 * total * total - needed);
        let disc = b * b - 4.0 * a3 * c;
        if disc < 0.0 {
            return None;
        }
        // Beyond n_max on the estimated curve the pump prices the flow at n_max: the estimate is
        // the system curve of the valves as they throttle now, and they open as the pump delivers
        // less than they bought (the artificial scarcity), which lowers the curve. Refusing it
        // would leave the valve asking without any offer, and, closed, unable to lower the curve.
        let n_est = ((-b + disc.sqrt()) / (2.0 * a3)).clamp(p.speed_min, p.speed_max);
        // A member of a parallel set without an operating point of its own measures the set's
        // pressure, which a running member holds at the flow that member delivers: "keep the
        // present pressure" would price any flow at that member's pressure and undercut it, the
        // sales would pass to the stopped member at the next negotiation and back (each time a
        // pump restarting from rest). It prices at n_max instead, as a flow beyond n_max is
        // priced: a running member, on its own estimate, is never dearer, so the set runs on
        // one pump until that one's estimate reaches n_max (docs/families.md).
        let n_est = if !known && me.in_parallel_set { p.speed_max } else { n_est };
        let [b1, b2, b3, b4, b5] = p.beta;
        let power =
            b1 * total.powi(3) + b2 * total * total * n_est + b3 * total * n_est * n_est + b4 * n_est.powi(3) + b5;
        Some(self.plan.params.d_power * power.max(p.power_min))
    }

    /// The flows (m³/h) for which it asks its upstream neighbours' offer curve: its levels, and
    /// below the first level the finer steps j · Q_max / n_offers², where the valves' demands
    /// lie and the price (the pumps' base power) hardly depends on the flow; a flow between two
    /// of them is priced at the next one up, the cheapest covering offer.
    fn curve_flows(&self) -> Vec<f64> {
        let mut flows = self.levels.clone();
        if let Some(&first) = flows.first() {
            let levels = self.plan.params.n_offers.max(1);
            flows.extend((1..levels).map(|j| j as f64 * first / levels as f64));
        }
        flows
    }

    /// The flows it prices when asked for `wanted`: its levels and those of `wanted` it can
    /// deliver (above nothing, up to Q_max), in order.
    pub(super) fn priced_flows(&self, wanted: &[f64]) -> Vec<f64> {
        let Some(q_max) = self.pump.as_ref().map(|p| p.q_max) else { return Vec::new() };
        let mut flows = Vec::with_capacity(self.levels.len() + wanted.len());
        flows.extend_from_slice(&self.levels);
        flows.extend(wanted.iter().copied().filter(|&q| q > MET && q <= q_max));
        // (flows equal by `total_cmp` are the same number: an unstable sort orders them as a
        // stable one would)
        flows.sort_unstable_by(f64::total_cmp);
        flows.dedup();
        flows
    }

    /// Its offers for `flows` (Algorithm 2): its own cost at the total it would then deliver,
    /// plus what it would pay upstream for the flow (the cheapest covering offer of
    /// `from_upstream`, where it has upstream neighbours), less what it has earned already.
    /// More flow never costs less: the power polynomial can fall at high flow for a fixed
    /// speed, so the price is the running maximum over the flows. A flow it cannot price, or
    /// cannot buy upstream, gets no offer.
    pub fn price(&self, flows: &[f64], from_upstream: Option<&[(usize, Offer)]>) -> Vec<Offer> {
        let mut floor: f64 = 0.0;
        let upstream = from_upstream.map(PriceLadder::new);
        flows
            .iter()
            .filter_map(|&q| {
                let own = self.individual_cost(self.sold + q)?;
                let purchase = match &upstream {
                    None => 0.0,
                    Some(ladder) => ladder.cheapest_covering(q)?,
                };
                floor = floor.max(own + purchase - self.earned).max(0.0);
                Some(Offer { flow: q, price: floor })
            })
            .collect()
    }

    /// Set its operating point (Q m³/h, Δp bar), as at a negotiation's start.
    #[cfg(test)]
    pub(super) fn set_operating(&mut self, operating: (f64, f64)) {
        self.operating = operating;
    }

    /// Its offers for the ask it serves, with what its own asks brought; the curves it fetched
    /// are held from now on.
    fn answer(&mut self, serving: Serving) -> Outgoing {
        let purpose = self.plan.schedule.asks[serving.ask].purpose;
        let upstream = !self.plan.schedule.upstream[self.me].is_empty();
        let offers = if !upstream {
            self.price(&serving.flows, None)
        } else if purpose.on_held_curves() {
            if serving.fetch {
                self.curves = Some(serving.gathered);
            }
            self.price(&serving.flows, self.curves.as_deref())
        } else {
            self.price(&serving.flows, Some(&serving.gathered))
        };
        if purpose == Purpose::Curve {
            let asker = self.plan.schedule.asks[serving.ask].asker;
            if !self.holders.contains(&asker) {
                self.holders.push(asker);
            }
        }
        let flat: Vec<f64> = offers.iter().flat_map(|o| [o.flow, o.price]).collect();
        self.message(&serving.to, OFFERS, &flat)
    }

    fn log(&mut self, round: usize, bidding: usize, seller: usize, offer: Offer, budget: f64) {
        if self.logs() {
            let row = LogRow { time: self.time, round: self.round, bidding, buyer: self.me, seller, offer, budget };
            self.rows.push((round, row));
        }
    }
}

impl AgentLogic for MarketAgent {
    fn id(&self) -> &str {
        &self.plan.ids[self.me]
    }

    fn rounds(&self) -> usize {
        self.plan.schedule.slots.len() * self.plan.params.bidding_rounds.max(1)
    }

    fn observe(&mut self, sensors: &Sensors, _inbox: &[Message]) {
        // What reached it between periods belongs to a negotiation gone by.
        self.negotiating = sensors.time + 1e-9 >= self.next_round;
        if !self.negotiating {
            return;
        }
        self.next_round = sensors.time + self.plan.params.negotiation_period;
        self.round += 1;
        self.time = sensors.time;
        (self.sold, self.earned, self.bought, self.spent) = (0.0, 0.0, 0.0, 0.0);
        (self.curves, self.stale_due, self.buying, self.serving) = (None, false, None, None);
        self.holders.clear();
        self.rows.clear();
        self.operating = (sensors.observation.flow, sensors.observation.pressure_difference);
        self.demand = sensors.demand;
    }

    fn propose(&mut self, round: usize) -> Vec<Outgoing> {
        if !self.negotiating {
            return Vec::new();
        }
        let plan = self.plan.clone();
        let schedule = &plan.schedule;
        match self.slot(round).0 {
            Slot::Request(a) if schedule.asks[a].asker == self.me => {
                let ask = &schedule.asks[a];
                let to = &self.plan.ids[ask.asked];
                match ask.parent {
                    None => {
                        if round % schedule.slots.len() == schedule.turns[ask.turn].start {
                            self.buying = self.start_turn();
                        }
                        let Some(b) = &self.buying else { return Vec::new() };
                        vec![self.message(to, REQUEST, &[b.remaining])]
                    }
                    Some(parent) => {
                        // A forward of the flows it prices, or a request for a curve it needs.
                        let Some(s) = self.serving.as_ref().filter(|s| s.ask == parent) else { return Vec::new() };
                        if !schedule.asks[parent].purpose.on_held_curves() {
                            vec![self.message(to, REQUEST, &s.flows)]
                        } else if s.fetch {
                            vec![self.message(to, REQUEST, &self.curve_flows())]
                        } else {
                            Vec::new()
                        }
                    }
                }
            }
            Slot::Offers(a) if schedule.asks[a].asked == self.me => match self.serving.take() {
                Some(s) if s.ask == a => vec![self.answer(s)],
                other => {
                    self.serving = other;
                    Vec::new()
                }
            },
            Slot::Accept(t) if schedule.turns[t].buyer == self.me => {
                let Some(b) = self.buying.take() else { return Vec::new() };
                let Some((seller, offer)) = best_offer(&b.offers, b.remaining, b.budget) else { return Vec::new() };
                self.bought += offer.flow;
                self.spent += offer.price;
                let bidding = self.slot(round).1;
                self.log(round, bidding, seller, offer, b.budget);
                vec![self.message(&self.plan.ids[seller], ACCEPT, &[offer.flow, offer.price])]
            }
            Slot::Stale { .. } if self.stale_due => {
                self.stale_due = false;
                let holders = std::mem::take(&mut self.holders);
                holders.iter().map(|&d| self.message(&plan.ids[d], STALE, &[])).collect()
            }
            _ => Vec::new(),
        }
    }

    fn receive(&mut self, round: usize, inbox: &[Message]) {
        if !self.negotiating {
            return;
        }
        let plan = self.plan.clone();
        let schedule = &plan.schedule;
        match self.slot(round).0 {
            Slot::Request(a) if schedule.asks[a].asked == self.me => {
                let ask = &schedule.asks[a];
                for m in inbox {
                    let Some(wanted) = self.of_now(m, REQUEST) else { continue };
                    let fetch =
                        ask.purpose.on_held_curves() && self.curves.is_none() && !schedule.upstream[self.me].is_empty();
                    let flows = self.priced_flows(&wanted[1..]);
                    self.serving = Some(Serving { ask: a, to: m.from.clone(), flows, gathered: Vec::new(), fetch });
                }
            }
            Slot::Offers(a) if schedule.asks[a].asker == self.me => {
                let ask = &schedule.asks[a];
                let budget = match ask.parent {
                    None => self.buying.as_ref().map_or(f64::INFINITY, |b| b.budget),
                    Some(_) => f64::INFINITY,
                };
                for m in inbox {
                    let Some(v) = self.of_now(m, OFFERS) else { continue };
                    for pair in v[1..].chunks_exact(2) {
                        let offer = Offer { flow: pair[0], price: pair[1] };
                        self.log(round, 0, ask.asked, offer, budget);
                        match (ask.parent, &mut self.buying, &mut self.serving) {
                            (None, Some(b), _) => b.offers.push((ask.asked, offer)),
                            (Some(_), _, Some(s)) => s.gathered.push((ask.asked, offer)),
                            _ => {}
                        }
                    }
                }
            }
            Slot::Accept(t) if schedule.turns[t].buyer != self.me => {
                for m in inbox {
                    let Some(v) = self.of_now(m, ACCEPT).filter(|v| v.len() == 3) else { continue };
                    self.sold += v[1];
                    self.earned += v[2];
                    self.stale_due |= !self.holders.is_empty();
                }
            }
            Slot::Stale { .. } => {
                for m in inbox {
                    if self.of_now(m, STALE).is_some() && self.curves.take().is_some() {
                        self.stale_due |= !self.holders.is_empty();
                    }
                }
            }
            _ => {}
        }
    }

    fn decide(&mut self) -> Decision {
        let action = match (self.negotiating, self.plan.kinds[self.me]) {
            (false, _) => Action::Hold,
            (true, AgentKind::Valve) => Action::Flow(self.bought),
            (true, AgentKind::Pump) => Action::Flow(self.sold * (1.0 - self.plan.params.scarcity)),
        };
        Decision { action, outgoing: Vec::new() }
    }
}

impl MarketAgent {
    /// The start of its turn: what it still needs and may pay; `None` where its goal is met.
    /// A valve's goal is its demand, its budget the cost of not meeting it at all, less what it
    /// has paid already (λ_valve · Q_demand² − spent); a pump's goal is what it sold (rule 2:
    /// it must deliver it), so it pays what its upstream asks. (With its earnings as budget, an
    /// intermediate pump serving many buyers cannot afford the whole: each buyer's quote priced
    /// its share as if alone, and the cost of flow grows faster than the flow.)
    fn start_turn(&self) -> Option<Buying> {
        let (goal, budget) = match self.plan.kinds[self.me] {
            AgentKind::Valve => (self.demand, self.weight * self.demand * self.demand - self.spent),
            AgentKind::Pump => (self.sold, f64::INFINITY),
        };
        let remaining = goal - self.bought;
        // A demand that is not a number asks, but buys nothing: no seller prices a NaN flow.
        if remaining <= MET { None } else { Some(Buying { remaining, budget, offers: Vec::new() }) }
    }
}
