//! The market mechanism (paper §2.3.3): agents buy and sell volume-flow guarantees, talking only
//! to hydraulic neighbours through the bus; no system model, simple rules, every decision
//! written to a negotiation log.
//!
//! Every negotiation period a round (paper Algorithm 1) starts from nothing sold: agents with a
//! demand buy in order — **downstream first** by default (the paper's rule 5; its Algorithm 1's
//! comment says upstream first, which starves the upper zone: a pump would buy before it has
//! sold; both orders are available as `downstream_first` = 1 / 0). A buyer's budget is the cost of
//! not meeting its goal: λ_valve · Q_demand² for a valve; for a pump, which must deliver what it
//! sold, whatever its upstream asks. It
//! asks its upstream neighbours for offers and buys the cheapest that covers its remaining demand
//! within budget, else the largest it can afford; `bidding_rounds` repeat this for what is left.
//! A pump asked for offers (Algorithm 2) prices flow levels j · Q_max / n_offers and the flow
//! asked for: its own cost d_power · P_est at the total it would then deliver, P_est from the
//! system curve l_est = Δp/Q² through its measured operating point, the speed that gives that
//! pressure (a quadratic) and the power curve; plus what it would pay upstream for that flow
//! (pump 2 buys from pump 1): the cheapest covering offer of its upstream neighbours; minus
//! what it has already earned in this round. Asked by a valve, a pump asks its upstream
//! neighbours for offers on the flows it prices; asked by a pump, it prices from the offer
//! curves it holds from its own upstream neighbours (the cheapest covering offer on them),
//! asked for once (for its levels, finer below the first) and kept
//! until one of them, or a pump upstream of it, sells. A quote thus travels one hop up, not
//! down the whole chain of pumps in series, and a purchase costs the same however many pumps lie
//! below (on the booster station, whose pump 1 has nothing upstream, every price is exact). A flow whose
//! pressure lies beyond n_max on the estimated curve is priced at n_max (the curve is that of the
//! valves as they throttle now; they open as the pump delivers less than sold). Flows above its
//! flow at n_max against no head, or that it cannot buy upstream, get no offer.
//!
//! Between rounds the local PI loops drive each valve to what it bought and each pump to what it
//! sold less the artificial scarcity, so that valves open fully instead of throttling against
//! the pump.
//!
//! These rules assume consumers fed along a tree: every valve has one way back to the source,
//! so that "upstream" is defined and a pump's sales are what lies downstream of it. On a meshed
//! network (a ring main, a second source) water reaches a valve along several paths, the upstream
//! order follows the nearest path only, and a valve can be left without any offer; the registry
//! refuses to build the market there ([`supply_loop`] names the loop).

use agents::bus::{decode_values, encode_values};
use agents::{Action, AgentKind, Agents, Topology, Transport};
use hydraulics::{LinkKind, Network, Pump};

use crate::{ControlInput, ControlOutput, Controller, ControllerReport, ReportPanel};

/// Parameters of the market (`fluidmas run --controller market --param …`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MarketParams {
    /// Bidding rounds per negotiation.
    pub bidding_rounds: usize,
    /// Artificial scarcity: pumps deliver this fraction less than they sold.
    pub scarcity: f64,
    /// Flow levels a pump offers.
    pub n_offers: usize,
    /// Time between negotiations (s).
    pub negotiation_period: f64,
    /// Price of a watt of estimated pump power (1/W).
    pub d_power: f64,
    /// Buying order: downstream first (true) or upstream first.
    pub downstream_first: bool,
    /// What the negotiation log keeps ([`LogSampling`]).
    pub log: LogSampling,
}

/// Which negotiation rounds the market's log keeps, and how many rows at most.
///
/// The log holds every offer seen and every purchase made in the rounds it keeps: rounds 1,
/// 1 + N, 1 + 2N, … for `every` = N (0: none). Past `max_rows` rows the stride doubles and the
/// rows of the rounds it no longer keeps are dropped, so that the log still spans the whole run:
/// a run of R rounds of r rows each keeps every 2^k-th kept round, for the least k with
/// R r / (N 2^k) ≤ `max_rows`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LogSampling {
    pub every: u64,
    pub max_rows: usize,
}

impl LogSampling {
    /// Every round, up to 4,000,000 rows (about 280 MB of CSV): a 30-minute run of the booster
    /// station (3,600 rounds of about 170 rows, 5 × that at most with 5 bidding rounds) keeps
    /// every round; one of a 20-zone building (11 to 14 million rows) every 4th or 8th.
    pub const DEFAULT: LogSampling = LogSampling { every: 1, max_rows: 4_000_000 };
    /// No log.
    pub const OFF: LogSampling = LogSampling { every: 0, ..LogSampling::DEFAULT };
}

impl Default for LogSampling {
    fn default() -> Self {
        LogSampling::DEFAULT
    }
}

impl Default for MarketParams {
    fn default() -> Self {
        MarketParams {
            bidding_rounds: 1,
            scarcity: 0.02,
            n_offers: 20,
            negotiation_period: 0.5,
            d_power: 1e-4,
            downstream_first: true,
            log: LogSampling::DEFAULT,
        }
    }
}

/// Operating points below this flow (m³/h) are taken as "no operating point yet".
const NO_FLOW: f64 = 0.05;
/// Demands below this (m³/h) are met.
const MET: f64 = 1e-9;

/// One offer: a flow guarantee (m³/h) and its price.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Offer {
    pub flow: f64,
    pub price: f64,
}

/// What a pump agent knows of itself: its curves (its own data sheet) and its measured state.
#[derive(Debug, Clone)]
struct PumpSelf {
    pump: Pump,
    /// Largest flow it would offer: its flow at n_max against no head (m³/h).
    q_max: f64,
}

/// One line of the negotiation log.
#[derive(Debug, Clone, Copy)]
struct LogRow {
    time: f64,
    round: u64,
    /// 0 for an offer seen, else the bidding round of a purchase.
    bidding: usize,
    buyer: usize,
    seller: usize,
    offer: Offer,
    budget: f64,
}

/// A loop of the supply graph, or `None` where the consumers are fed along a tree: the indices
/// of the links on it, in order around it. The supply graph holds every link but those that
/// discharge into an outlet; the reservoirs count as one node, the source (two tanks joined
/// through the network are a loop through it); links joining the same two nodes (pumps in
/// parallel in one booster set, a doubled pipe) act as one branch and make no loop.
pub fn supply_loop(network: &Network) -> Option<Vec<usize>> {
    use hydraulics::NodeKind;
    let source = network.nodes.iter().position(|n| matches!(n.kind, NodeKind::Reservoir { .. }))?;
    let vertex = |i: usize| if matches!(network.nodes[i].kind, NodeKind::Reservoir { .. }) { source } else { i };
    // A spanning forest grown link by link; the first link between two nodes it already joins
    // (and not parallel to a link of the forest) closes a loop.
    let mut forest: Vec<Vec<(usize, usize)>> = vec![Vec::new(); network.nodes.len()];
    let mut root: Vec<usize> = (0..network.nodes.len()).collect();
    fn find(root: &mut [usize], mut i: usize) -> usize {
        while root[i] != i {
            root[i] = root[root[i]];
            i = root[i];
        }
        i
    }
    for (k, link) in network.links.iter().enumerate() {
        if network.nodes[link.to].kind == NodeKind::Outlet {
            continue;
        }
        let (a, b) = (vertex(link.from), vertex(link.to));
        if a == b || forest[a].iter().any(|&(m, _)| m == b) {
            continue;
        }
        let (ra, rb) = (find(&mut root, a), find(&mut root, b));
        if ra != rb {
            root[ra] = rb;
            forest[a].push((b, k));
            forest[b].push((a, k));
            continue;
        }
        // The path from a to b in the forest, by a search that remembers how it came.
        let mut came: Vec<Option<(usize, usize)>> = vec![None; network.nodes.len()];
        let mut queue = std::collections::VecDeque::from([a]);
        came[a] = Some((a, usize::MAX));
        while let Some(u) = queue.pop_front() {
            for &(m, l) in &forest[u] {
                if came[m].is_none() {
                    came[m] = Some((u, l));
                    queue.push_back(m);
                }
            }
        }
        let mut ring = vec![k];
        let mut at = b;
        while let Some((prev, l)) = came[at].filter(|_| at != a) {
            ring.push(l);
            at = prev;
        }
        return Some(ring);
    }
    None
}

/// The market controller.
pub struct Market {
    params: MarketParams,
    topology: Topology,
    valve_weight: Vec<f64>,
    ids: Vec<String>,
    kinds: Vec<AgentKind>,
    order: Vec<usize>,
    upstream: Vec<Vec<usize>>,
    pumps: Vec<Option<PumpSelf>>,
    /// For each pump, the pumps that buy from it (those it is upstream of).
    downstream: Vec<Vec<usize>>,
    next_round: f64,
    // State of the current round, per agent.
    sold: Vec<f64>,
    earned: Vec<f64>,
    bought: Vec<f64>,
    spent: Vec<f64>,
    /// Each pump's upstream neighbours' offer curves for its levels, as last received; `None`
    /// until asked, and again once one of those neighbours (or one upstream of it) sells.
    upstream_offers: Vec<Option<Vec<(usize, Offer)>>>,
    // The operating point each pump measured at the start of the round.
    operating: Vec<(f64, f64)>,
    round: u64,
    /// Every offer seen and every purchase made in the rounds the log keeps, formatted only for
    /// the report.
    log: Vec<LogRow>,
    /// The log keeps the rounds 1 + k · `log_stride` (`log_stride` a multiple of
    /// [`LogSampling::every`]; 0 for none).
    log_stride: u64,
    sold_series: Vec<Vec<(f64, f64)>>,
    price_series: Vec<(f64, f64)>,
}

impl Market {
    pub fn new(network: &Network, agents: &Agents, params: MarketParams) -> Self {
        let n = agents.len();
        let depth = agents.depths(network);
        let mut order: Vec<usize> = (0..n).collect();
        order.sort_by_key(|&i| (std::cmp::Reverse(depth[i]), i));
        if !params.downstream_first {
            order.reverse();
        }
        let pumps = agents
            .list
            .iter()
            .map(|a| match &network.links[a.link].kind {
                LinkKind::Pump(p) => {
                    let [a1, a2, a3] = p.alpha;
                    let n = p.speed_max;
                    let q_max = (-a2 * n - ((a2 * n).powi(2) - 4.0 * a1 * a3 * n * n).sqrt()) / (2.0 * a1);
                    Some(PumpSelf { pump: p.clone(), q_max })
                }
                _ => None,
            })
            .collect();
        let upstream = agents.upstream_pumps(network);
        let mut downstream = vec![Vec::new(); n];
        for (i, sellers) in upstream.iter().enumerate() {
            for &s in sellers {
                downstream[s].push(i);
            }
        }
        Market {
            params,
            topology: Topology::hydraulic_neighbours(network, agents),
            valve_weight: agents.list.iter().map(|a| a.weight).collect(),
            ids: agents.list.iter().map(|a| a.id.clone()).collect(),
            kinds: agents.list.iter().map(|a| a.kind).collect(),
            order,
            upstream,
            pumps,
            downstream,
            next_round: 0.0,
            sold: vec![0.0; n],
            earned: vec![0.0; n],
            bought: vec![0.0; n],
            spent: vec![0.0; n],
            upstream_offers: vec![None; n],
            operating: vec![(0.0, 0.0); n],
            round: 0,
            log: Vec::new(),
            log_stride: params.log.every,
            sold_series: vec![Vec::new(); n],
            price_series: Vec::new(),
        }
    }

    /// Individual cost b_ind = d_power · P_est of pump agent `i` delivering `total` (m³/h) in
    /// all, by the rule-based estimate from its operating point; `None` where its curves give no
    /// speed for the pressure needed.
    fn individual_cost(&self, i: usize, total: f64) -> Option<f64> {
        let me = self.pumps[i].as_ref()?;
        let p = &me.pump;
        let [a1, a2, a3] = p.alpha;
        let (q, dp) = self.operating[i];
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
        let [b1, b2, b3, b4, b5] = p.beta;
        let power =
            b1 * total.powi(3) + b2 * total * total * n_est + b3 * total * n_est * n_est + b4 * n_est.powi(3) + b5;
        Some(self.params.d_power * power.max(p.power_min))
    }

    /// Pump agent `i`'s flow levels j · Q_max / n_offers (m³/h), j = 1 … n_offers.
    fn levels(&self, i: usize) -> Vec<f64> {
        let Some(q_max) = self.pumps[i].as_ref().map(|p| p.q_max) else { return Vec::new() };
        let levels = self.params.n_offers.max(1);
        (1..=levels).map(|j| j as f64 * q_max / levels as f64).collect()
    }

    /// The flows (m³/h) for which pump agent `i` asks its upstream neighbours' offer curve: its
    /// levels, and below the first level the finer steps j · Q_max / n_offers², where the
    /// valves' demands lie and the price (the pumps' base power) hardly depends on the flow; a
    /// flow between two of them is priced at the next one up, the cheapest covering offer.
    fn curve_flows(&self, i: usize) -> Vec<f64> {
        let mut flows = self.levels(i);
        if let Some(&first) = flows.first() {
            let levels = self.params.n_offers.max(1);
            flows.extend((1..levels).map(|j| j as f64 * first / levels as f64));
        }
        flows
    }

    /// Pump agent `i`'s offers for the flows `wanted` and its own levels (Algorithm 2). What it
    /// would buy upstream is priced from its upstream neighbours' offers for these flows, asked
    /// for through the bus, where `ask_upstream`; else from the offer curves it holds from them
    /// (asked for, for [`Self::curve_flows`], where it holds none that is current).
    fn offers(
        &mut self,
        i: usize,
        wanted: &[f64],
        ask_upstream: bool,
        time: f64,
        bus: &mut dyn Transport,
    ) -> Vec<Offer> {
        let Some(q_max) = self.pumps[i].as_ref().map(|p| p.q_max) else { return Vec::new() };
        let mut flows = self.levels(i);
        flows.extend(wanted.iter().copied().filter(|&q| q > MET && q <= q_max));
        flows.sort_by(f64::total_cmp);
        flows.dedup();
        let sellers = self.upstream[i].clone();
        let asked;
        let from_upstream = if sellers.is_empty() {
            None
        } else if ask_upstream {
            asked = self.collect_offers(i, &sellers, &flows, f64::INFINITY, time, bus);
            Some(asked.as_slice())
        } else {
            if self.upstream_offers[i].is_none() {
                let curve_flows = self.curve_flows(i);
                let curves = self.collect_offers(i, &sellers, &curve_flows, f64::INFINITY, time, bus);
                self.upstream_offers[i] = Some(curves);
            }
            self.upstream_offers[i].as_deref()
        };
        // More flow never costs less: the power polynomial can fall at high flow for a fixed
        // speed, so the price is the running maximum over the flows.
        let mut floor: f64 = 0.0;
        flows
            .into_iter()
            .filter_map(|q| {
                let own = self.individual_cost(i, self.sold[i] + q)?;
                let purchase = match from_upstream {
                    None => 0.0,
                    Some(o) => cheapest_covering(o, q, f64::INFINITY)?.1.price,
                };
                floor = floor.max(own + purchase - self.earned[i]).max(0.0);
                Some(Offer { flow: q, price: floor })
            })
            .collect()
    }

    /// Buyer `b` asks each of `sellers` for offers covering `wanted` over the bus; the sellers'
    /// answers as they arrive.
    fn collect_offers(
        &mut self,
        b: usize,
        sellers: &[usize],
        wanted: &[f64],
        budget: f64,
        time: f64,
        bus: &mut dyn Transport,
    ) -> Vec<(usize, Offer)> {
        let mut all = Vec::new();
        for &s in sellers {
            let mut request = vec![self.round as f64];
            request.extend_from_slice(wanted);
            if bus.send(&self.ids[b], &self.ids[s], "request", encode_values(&request)).is_err() {
                continue; // not a neighbour: the topology is derived so that this does not happen
            }
            // Seller side: answer the requests that reached it.
            for m in bus.receive(&self.ids[s]) {
                let Some(v) = decode_values(&m.payload) else { continue };
                if m.topic != "request" || v.first() != Some(&(self.round as f64)) {
                    continue;
                }
                // a valve's request is passed one hop up; a pump's is priced from held curves
                let offers = self.offers(s, &v[1..], self.kinds[b] == AgentKind::Valve, time, bus);
                let flat: Vec<f64> =
                    std::iter::once(self.round as f64).chain(offers.iter().flat_map(|o| [o.flow, o.price])).collect();
                let _ = bus.send(&self.ids[s], &m.from, "offers", encode_values(&flat));
            }
            // Buyer side: the offers that came back.
            for m in bus.receive(&self.ids[b]) {
                let Some(v) = decode_values(&m.payload) else { continue };
                if m.topic != "offers" || v.first() != Some(&(self.round as f64)) {
                    continue;
                }
                for pair in v[1..].chunks_exact(2) {
                    let offer = Offer { flow: pair[0], price: pair[1] };
                    self.write_log(LogRow { time, round: self.round, bidding: 0, buyer: b, seller: s, offer, budget });
                    all.push((s, offer));
                }
            }
        }
        all
    }

    /// One negotiation round (Algorithm 1) at `time`.
    fn negotiate(&mut self, input: &ControlInput, bus: &mut dyn Transport) {
        self.round += 1;
        let time = input.time;
        for v in [&mut self.sold, &mut self.earned, &mut self.bought, &mut self.spent] {
            v.fill(0.0);
        }
        self.upstream_offers.fill(None);
        for (i, o) in input.observations.iter().enumerate() {
            self.operating[i] = (o.flow, o.pressure_difference);
        }
        for bidding in 1..=self.params.bidding_rounds.max(1) {
            for k in 0..self.order.len() {
                let i = self.order[k];
                let goal = match self.kinds[i] {
                    AgentKind::Valve => input.demands[i],
                    AgentKind::Pump => self.sold[i],
                };
                let remaining = goal - self.bought[i];
                if remaining <= MET || self.upstream[i].is_empty() {
                    continue;
                }
                let budget = match self.kinds[i] {
                    // the cost of not meeting its goal at all, less what it has paid already
                    AgentKind::Valve => self.valve_weight[i] * goal * goal - self.spent[i],
                    // A pump must deliver what it sold (rule 2), so it pays what its upstream
                    // asks. (With its earnings as budget, an intermediate pump serving many
                    // buyers cannot afford the whole: each buyer's quote priced its share as if
                    // alone, and the cost of flow grows faster than the flow.)
                    AgentKind::Pump => f64::INFINITY,
                };
                let sellers = self.upstream[i].clone();
                let offers = self.collect_offers(i, &sellers, &[remaining], budget, time, bus);
                let Some((seller, offer)) = best_offer(&offers, remaining, budget) else { continue };
                let accept = encode_values(&[self.round as f64, offer.flow, offer.price]);
                if bus.send(&self.ids[i], &self.ids[seller], "accept", accept).is_err() {
                    continue;
                }
                self.bought[i] += offer.flow;
                self.spent[i] += offer.price;
                self.write_log(LogRow { time, round: self.round, bidding, buyer: i, seller, offer, budget });
                // Seller side: book the sale if the acceptance reached it.
                for m in bus.receive(&self.ids[seller]) {
                    let Some(v) = decode_values(&m.payload) else { continue };
                    if m.topic == "accept" && v.len() == 3 && v[0] == self.round as f64 {
                        self.sold[seller] += v[1];
                        self.earned[seller] += v[2];
                        self.forget_curves_from(seller);
                    }
                }
            }
        }
        for i in 0..self.ids.len() {
            if self.kinds[i] == AgentKind::Pump {
                self.sold_series[i].push((time, self.sold[i]));
            }
        }
        let paid: f64 = (0..self.ids.len()).filter(|&i| self.kinds[i] == AgentKind::Valve).map(|i| self.spent[i]).sum();
        self.price_series.push((time, paid));
    }

    /// Pump `seller` has sold: the offer curves the pumps downstream of it hold from it, and
    /// those priced from them, are no longer current. (A pump holds a curve only while the
    /// pumps upstream of it hold theirs, so the walk stops at the first that holds none.)
    fn forget_curves_from(&mut self, seller: usize) {
        let mut stack = vec![seller];
        while let Some(s) = stack.pop() {
            for k in 0..self.downstream[s].len() {
                let d = self.downstream[s][k];
                if self.upstream_offers[d].take().is_some() {
                    stack.push(d);
                }
            }
        }
    }

    /// Add `row` to the log if its round is kept; past [`LogSampling::max_rows`] double the
    /// stride and drop the rows of the rounds no longer kept (never those of the first round,
    /// so that a log too small for one round holds that round).
    fn write_log(&mut self, row: LogRow) {
        let kept = |round: u64, stride: u64| stride > 0 && (round - 1).is_multiple_of(stride);
        if !kept(row.round, self.log_stride) {
            return;
        }
        self.log.push(row);
        let rounds = |log: &[LogRow]| (log.first().map(|r| r.round), log.last().map(|r| r.round));
        while self.log.len() > self.params.log.max_rows && matches!(rounds(&self.log), (Some(a), Some(b)) if a != b) {
            self.log_stride *= 2;
            let stride = self.log_stride;
            self.log.retain(|r| kept(r.round, stride));
        }
    }

    /// The negotiation log as CSV: one row per offer seen (empty `bidding_round`, accepted 0)
    /// and per purchase (its bidding round 1, 2, …, accepted 1); ids holding a comma or a
    /// double quote are quoted.
    fn negotiation_csv(&self) -> String {
        use std::fmt::Write;
        // The ids as CSV fields, quoted once; the numbers need no quoting. Writing into a String
        // cannot fail.
        let ids: Vec<String> = self.ids.iter().map(|id| csv_field(id)).collect();
        let mut out = String::with_capacity(64 * (self.log.len() + 1));
        out.push_str("time_s,round,bidding_round,buyer,seller,flow_m3h,price,budget,accepted\n");
        for r in &self.log {
            let _ = write!(out, "{},{},", r.time, r.round);
            if r.bidding > 0 {
                let _ = write!(out, "{}", r.bidding);
            }
            let _ = writeln!(
                out,
                ",{},{},{:.6},{:.9},{:.9},{}",
                ids[r.buyer],
                ids[r.seller],
                r.offer.flow,
                r.offer.price,
                r.budget,
                if r.bidding > 0 { 1 } else { 0 }
            );
        }
        out
    }
}

/// `text` as one CSV field: quoted where it holds a comma, a double quote or a line break.
fn csv_field(text: &str) -> String {
    // A writer into memory: no I/O that could fail, and the field is UTF-8 text.
    let mut w = csv::WriterBuilder::new().terminator(csv::Terminator::Any(b'\n')).from_writer(Vec::new());
    w.write_field(text).expect("CSV into memory");
    w.write_record(None::<&[u8]>).expect("CSV into memory");
    let bytes = w.into_inner().expect("CSV into memory");
    String::from_utf8(bytes).expect("CSV of a UTF-8 field").trim_end_matches('\n').to_string()
}

/// The cheapest offer that covers `need` within `budget`, else the largest one within budget.
fn best_offer(offers: &[(usize, Offer)], need: f64, budget: f64) -> Option<(usize, Offer)> {
    cheapest_covering(offers, need, budget).or_else(|| {
        valid(offers).filter(|(_, o)| o.price <= budget).max_by(|a, b| a.1.flow.total_cmp(&b.1.flow)).copied()
    })
}

/// The offers a buyer considers: those of a finite flow and price (one that is not a number
/// is no offer; compared as it is, a NaN flow would be the largest of all).
fn valid(offers: &[(usize, Offer)]) -> impl Iterator<Item = &(usize, Offer)> {
    offers.iter().filter(|(_, o)| o.flow.is_finite() && o.price.is_finite())
}

/// The cheapest offer (with its seller) of at least `flow` within `budget`; of equal prices the
/// smallest flow.
fn cheapest_covering(offers: &[(usize, Offer)], flow: f64, budget: f64) -> Option<(usize, Offer)> {
    valid(offers)
        .filter(|(_, o)| o.flow >= flow - MET && o.price <= budget)
        .min_by(|a, b| a.1.price.total_cmp(&b.1.price).then(a.1.flow.total_cmp(&b.1.flow)))
        .copied()
}

impl Controller for Market {
    fn name(&self) -> &str {
        "market"
    }

    fn parameters(&self) -> Vec<(String, f64)> {
        let p = &self.params;
        vec![
            ("bidding_rounds".into(), p.bidding_rounds as f64),
            ("scarcity".into(), p.scarcity),
            ("n_offers".into(), p.n_offers as f64),
            ("negotiation_period".into(), p.negotiation_period),
            ("d_power".into(), p.d_power),
            ("downstream_first".into(), if p.downstream_first { 1.0 } else { 0.0 }),
        ]
    }

    fn topology(&self) -> Topology {
        self.topology.clone()
    }

    fn control(&mut self, input: &ControlInput, bus: &mut dyn Transport) -> ControlOutput {
        if input.time + 1e-9 < self.next_round {
            return ControlOutput { actions: vec![Action::Hold; self.ids.len()] };
        }
        self.next_round = input.time + self.params.negotiation_period;
        self.negotiate(input, bus);
        let actions = (0..self.ids.len())
            .map(|i| match self.kinds[i] {
                AgentKind::Valve => Action::Flow(self.bought[i]),
                AgentKind::Pump => Action::Flow(self.sold[i] * (1.0 - self.params.scarcity)),
            })
            .collect();
        ControlOutput { actions }
    }

    fn report(&self) -> ControllerReport {
        let series = (0..self.ids.len())
            .filter(|&i| self.kinds[i] == AgentKind::Pump)
            .map(|i| (self.ids[i].clone(), self.sold_series[i].clone()))
            .collect();
        let log = self.negotiation_csv();
        ControllerReport {
            files: vec![("negotiation.csv".into(), log)],
            panels: vec![
                ReportPanel {
                    title: "market: flow guarantees sold per pump".into(),
                    y_label: "Q (m³/h)".into(),
                    series,
                },
                ReportPanel {
                    title: "market: paid by the valves per round".into(),
                    y_label: "price (–)".into(),
                    series: vec![("Σ valves".into(), self.price_series.clone())],
                },
            ],
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use agents::{Bus, CostWeights, Observation};

    fn setup() -> (Network, Agents) {
        let (net, agents) = agents::booster_station();
        (net, agents)
    }

    /// One negotiation on a generated chain of `pumps` pumps with `valves` valves each, every
    /// valve asking for 0.1 m³/h: the market after it, the agents and the bus.
    fn one_negotiation_on_a_chain(pumps: usize, valves: usize) -> (Market, Agents, Bus) {
        let net = hydraulics::generate::booster_chain(pumps, valves, 0.05);
        let agents = Agents::from_network(&net, &CostWeights::default());
        let mut m = Market::new(&net, &agents, MarketParams::default());
        let ids: Vec<String> = agents.list.iter().map(|a| a.id.clone()).collect();
        let mut bus = Bus::new(&ids, m.topology(), &[], 0).unwrap();
        let obs = vec![Observation::default(); agents.len()];
        let demands: Vec<f64> =
            agents.list.iter().map(|a| if a.kind == AgentKind::Valve { 0.1 } else { 0.0 }).collect();
        m.control(&ControlInput { time: 0.0, observations: &obs, demands: &demands }, &mut bus);
        (m, agents, bus)
    }

    #[test]
    fn on_a_generated_chain_of_ten_pumps_every_demand_is_bought_from_the_neighbour_upstream() {
        // 0.1 m³/h each: 10 m³/h through the first pump, within what one GF80 can deliver.
        let (m, agents, bus) = one_negotiation_on_a_chain(10, 10);
        assert_eq!(bus.stats().refused, 0);
        for i in agents.valves() {
            assert!((m.bought[i] - 0.1).abs() < 1e-9, "{} bought {}", agents.list[i].id, m.bought[i]);
        }
        // each pump sells its own zone's 10 valves plus everything downstream of it
        for (k, i) in agents.pumps().enumerate() {
            let expected = 0.1 * 10.0 * (10 - k) as f64;
            assert!((m.sold[i] - expected).abs() < 1e-9, "{} sold {} ≠ {expected}", agents.list[i].id, m.sold[i]);
        }
    }

    /// Messages sent in one negotiation on a chain of `pumps` pumps, 4 valves each, with every
    /// valve asking for 0.1 m³/h (and buying it); and the number of agents.
    fn messages_in_one_negotiation(pumps: usize) -> (u64, usize) {
        let (m, agents, bus) = one_negotiation_on_a_chain(pumps, 4);
        for i in agents.valves() {
            assert!((m.bought[i] - 0.1).abs() < 1e-9, "{pumps} pumps: {} bought {}", agents.list[i].id, m.bought[i]);
        }
        (bus.stats().sent.iter().sum(), agents.len())
    }

    #[test]
    fn messages_per_agent_do_not_grow_with_the_pumps_in_series() {
        // A valve's request goes one hop past its own pump, whatever lies below: a request and
        // the offers back to its pump and from the pump below it, and the acceptance (5, 3 in
        // the lowest zone); a pump's purchase the same, and the offer curves pumps ask for once.
        // Asked down the whole chain it would be 2 per pump below, 11 per agent on 10 pumps.
        let (short, short_agents) = messages_in_one_negotiation(5);
        let (long, long_agents) = messages_in_one_negotiation(10);
        let (a, b) = (short as f64 / short_agents as f64, long as f64 / long_agents as f64);
        assert!(b <= a + 0.5, "{a:.2} messages per agent on 5 pumps, {b:.2} on 10");
        assert!(b <= 5.5, "{b:.2} messages per agent on 10 pumps");
    }

    /// The rounds in the negotiation log of `rounds` negotiations on the booster station with
    /// every valve asking for 0.5 m³/h, logged as `log` says; and the rows of one round.
    fn logged_rounds(rounds: usize, log: LogSampling) -> (Vec<u64>, usize) {
        let (net, agents) = setup();
        let mut m = Market::new(&net, &agents, MarketParams { log, ..MarketParams::default() });
        let ids: Vec<String> = agents.list.iter().map(|a| a.id.clone()).collect();
        let mut bus = Bus::new(&ids, m.topology(), &[], 0).unwrap();
        let obs = vec![Observation { flow: 1.0, pressure_difference: 0.5, ..Observation::default() }; agents.len()];
        let demands: Vec<f64> =
            agents.list.iter().map(|a| if a.kind == AgentKind::Valve { 0.5 } else { 0.0 }).collect();
        for k in 0..rounds {
            let time = k as f64 * m.params.negotiation_period;
            m.control(&ControlInput { time, observations: &obs, demands: &demands }, &mut bus);
        }
        let csv = m.negotiation_csv();
        let mut reader = csv::Reader::from_reader(csv.as_bytes());
        let rows: Vec<u64> = reader.records().map(|r| r.unwrap()[1].parse().unwrap()).collect();
        let per_round = rows.iter().filter(|&&r| r == 1).count();
        let mut kept = rows;
        kept.dedup();
        (kept, per_round)
    }

    #[test]
    fn the_negotiation_log_keeps_every_nth_round_and_thins_itself_past_its_rows() {
        let (all, per_round) = logged_rounds(40, LogSampling::DEFAULT);
        assert_eq!(all, (1..=40).collect::<Vec<u64>>());
        assert!(per_round > 5, "{per_round} rows a round");
        let (every_third, _) = logged_rounds(40, LogSampling { every: 3, ..LogSampling::DEFAULT });
        assert_eq!(every_third, (0..14).map(|k| 1 + 3 * k).collect::<Vec<u64>>());
        assert!(logged_rounds(40, LogSampling::OFF).0.is_empty());
        // room for 10 rounds of 40: every 4th round (40 / 4 = 10 rounds), still from the first
        // round to the last quarter of the run
        let (thinned, _) = logged_rounds(40, LogSampling { every: 1, max_rows: 10 * per_round });
        assert_eq!(thinned, (0..10).map(|k| 1 + 4 * k).collect::<Vec<u64>>());
        // a log too small for one round holds the first
        assert_eq!(logged_rounds(10, LogSampling { every: 1, max_rows: 1 }).0, vec![1]);
    }

    #[test]
    fn ids_are_quoted_in_the_negotiation_log_only_where_they_must_be() {
        assert_eq!(csv_field("pump1"), "pump1");
        assert_eq!(csv_field("zone 1, valve 2"), "\"zone 1, valve 2\"");
        assert_eq!(csv_field("the \"top\" valve"), "\"the \"\"top\"\" valve\"");
    }

    #[test]
    fn pump_offers_rise_with_the_offered_flow() {
        let (net, agents) = setup();
        let mut m = Market::new(&net, &agents, MarketParams::default());
        let ids: Vec<String> = agents.list.iter().map(|a| a.id.clone()).collect();
        let mut bus = Bus::new(&ids, m.topology(), &[], 0).unwrap();
        let p1 = agents.index("pump1").unwrap();
        for (q, dp) in [(0.0, 0.0), (0.0, 0.8), (2.0, 0.3)] {
            m.operating[p1] = (q, dp);
            let offers = m.offers(p1, &[0.5], true, 0.0, &mut bus);
            eprintln!("{q} {dp}: {offers:?}");
            assert!(!offers.is_empty(), "operating point ({q}, {dp})");
            for w in offers.windows(2) {
                assert!(w[1].flow > w[0].flow && w[1].price >= w[0].price, "{w:?}");
            }
            assert!(offers.iter().any(|o| (o.flow - 0.5).abs() < 1e-12), "an offer for exactly what was asked");
        }
    }

    #[test]
    fn an_offer_that_is_not_a_number_is_never_taken() {
        let offer = |flow, price| Offer { flow, price };
        let offers = [(0, offer(f64::NAN, 0.0)), (1, offer(0.5, f64::NAN)), (2, offer(0.4, 2.0)), (3, offer(0.6, 3.0))];
        assert_eq!(best_offer(&offers, 0.5, 10.0), Some((3, offer(0.6, 3.0))));
        // none covers 0.7: the largest within budget, not the NaN flow
        assert_eq!(best_offer(&offers, 0.7, 10.0), Some((3, offer(0.6, 3.0))));
        assert_eq!(best_offer(&offers, 0.7, 2.5), Some((2, offer(0.4, 2.0))));
        assert_eq!(best_offer(&offers[..2], 0.1, f64::INFINITY), None);
    }

    #[test]
    fn a_nan_observation_or_demand_gives_no_nan_set_point() {
        let (net, agents, obs, demands) = crate::testing::booster_at_rest();
        let mut m = Market::new(&net, &agents, MarketParams::default());
        let ids: Vec<String> = agents.list.iter().map(|a| a.id.clone()).collect();
        let mut bus = Bus::new(&ids, m.topology(), &[], 0).unwrap();
        let valve = agents.valves().next().unwrap();
        let mut unknown = demands.clone();
        unknown[valve] = f64::NAN;
        let mut broken = obs.clone();
        for o in &mut broken {
            (o.flow, o.pressure_difference) = (f64::NAN, f64::NAN);
        }
        for (k, (o, d)) in [(&obs, &unknown), (&broken, &demands), (&obs, &demands)].into_iter().enumerate() {
            let time = k as f64;
            bus.set_time(time);
            let out = m.control(&ControlInput { time, observations: o, demands: d }, &mut bus).actions;
            assert!(crate::testing::finite(&out), "round {k}: {out:?}");
            assert!(out.iter().all(|a| matches!(a, Action::Flow(_))), "round {k}: {out:?}");
            if k == 0 {
                assert_eq!(out[valve], Action::Flow(0.0), "a demand that is not a number buys nothing");
            }
            if k == 2 {
                assert!((m.bought[valve] - 0.4).abs() < 1e-9, "{}", m.bought[valve]);
            }
        }
        assert_eq!(bus.stats().refused, 0);
    }
}
