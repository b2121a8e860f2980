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
//! valves as they throttle now; they open as the pump delivers less than sold). Without an
//! operating point a pump keeps its present pressure, but a member of a parallel set prices at
//! n_max: the pressure it measures is the set's, which a running member holds. Flows above its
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
//!
//! Each pump and valve is a [`MarketAgent`] of its own, which owns only its agent's state and
//! learns of the others only through the bus; a negotiation is a fixed sequence of exchange
//! rounds, one message each ([`schedule`]), so that the same agents run in process, composed by
//! [`Market`], or one process per agent (crate `net`). A sale's news reaches the pumps holding
//! the seller's curve as `stale` messages. docs/market.md.

mod agent;
pub mod schedule;

use std::sync::Arc;

use agents::{AgentKind, Agents, Topology, Transport};
use hydraulics::{LinkKind, Network};

pub use agent::MarketAgent;
use agent::{Plan, PumpSelf};
use schedule::Schedule;

use crate::{Agency, ControlInput, ControlOutput, Controller, ControllerReport, ReportPanel};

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

/// One line of the negotiation log.
#[derive(Debug, Clone, Copy)]
pub struct LogRow {
    pub time: f64,
    /// The negotiation (1, 2, …).
    pub round: u64,
    /// 0 for an offer seen, else the bidding round of a purchase.
    pub bidding: usize,
    pub buyer: usize,
    pub seller: usize,
    pub offer: Offer,
    pub budget: f64,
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

/// Whether pump link `link` is a member of a parallel set: another pump joins the same two
/// nodes.
fn in_parallel_set(network: &Network, link: usize) -> bool {
    let me = &network.links[link];
    network
        .links
        .iter()
        .enumerate()
        .any(|(k, l)| k != link && matches!(l.kind, LinkKind::Pump(_)) && l.from == me.from && l.to == me.to)
}

/// The market controller: one [`MarketAgent`] per pump and valve, composed over the bus
/// ([`Agency`]) on the round schedule of [`schedule`]; it keeps the negotiation log and the
/// report's series from what the agents did.
pub struct Market {
    agency: Agency<MarketAgent>,
    plan: Arc<Plan>,
    log: NegotiationLog,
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
        let ids: Vec<String> = agents.list.iter().map(|a| a.id.clone()).collect();
        let kinds: Vec<AgentKind> = agents.list.iter().map(|a| a.kind).collect();
        let schedule = Schedule::new(&order, agents.upstream_pumps(network), &kinds);
        let plan = Arc::new(Plan { ids, kinds, schedule, params });
        let logics = agents
            .list
            .iter()
            .enumerate()
            .map(|(i, a)| {
                let pump = match &network.links[a.link].kind {
                    LinkKind::Pump(p) => Some(PumpSelf::new(p, in_parallel_set(network, a.link))),
                    _ => None,
                };
                MarketAgent::new(i, plan.clone(), a.weight, pump)
            })
            .collect();
        let topology = Topology::hydraulic_neighbours(network, agents);
        let agency = Agency::compose("market", parameters(&params), topology, logics, vec![Vec::new(); n]);
        Market {
            agency,
            plan,
            log: NegotiationLog { rows: Vec::new(), stride: params.log.every, max_rows: params.log.max_rows },
            sold_series: vec![Vec::new(); n],
            price_series: Vec::new(),
        }
    }

    /// After a negotiation at `time`: its rows into the log, in the order of the rounds that
    /// wrote them (one agent writes in a round), and each pump's sales and the valves' payments
    /// into the report's series.
    fn record(&mut self, time: f64) {
        let logics = self.agency.logics();
        // A counting sort of the rows over their rounds: where each round's rows start, then
        // each row (agent, index) in its place, in the order its agent wrote them.
        let rounds = logics.iter().flat_map(|l| l.rows()).map(|(round, _)| round + 1).max().unwrap_or(0);
        let mut start = vec![0; rounds + 1];
        for (round, _) in logics.iter().flat_map(|l| l.rows()) {
            start[round + 1] += 1;
        }
        for r in 0..rounds {
            start[r + 1] += start[r];
        }
        let mut order = vec![(0, 0); start[rounds]];
        for (a, l) in logics.iter().enumerate() {
            for (k, &(round, _)) in l.rows().iter().enumerate() {
                order[start[round]] = (a, k);
                start[round] += 1;
            }
        }
        for (a, k) in order {
            self.log.write(logics[a].rows()[k].1);
        }
        let kinds = &self.plan.kinds;
        for (i, l) in logics.iter().enumerate() {
            if kinds[i] == AgentKind::Pump {
                self.sold_series[i].push((time, l.sold()));
            }
        }
        let paid: f64 = (0..logics.len()).filter(|&i| kinds[i] == AgentKind::Valve).map(|i| logics[i].spent()).sum();
        self.price_series.push((time, paid));
    }

    /// The negotiation log as CSV: one row per offer seen (empty `bidding_round`, accepted 0)
    /// and per purchase (its bidding round 1, 2, …, accepted 1); ids holding a comma or a
    /// double quote are quoted.
    fn negotiation_csv(&self) -> String {
        use std::fmt::Write;
        // The ids as CSV fields, quoted once; the numbers need no quoting. Writing into a String
        // cannot fail.
        let ids: Vec<String> = self.plan.ids.iter().map(|id| csv_field(id)).collect();
        let mut out = String::with_capacity(64 * (self.log.rows.len() + 1));
        out.push_str("time_s,round,bidding_round,buyer,seller,flow_m3h,price,budget,accepted\n");
        for r in &self.log.rows {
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

/// The negotiation log: every offer seen and every purchase made in the rounds it keeps,
/// formatted only for the report.
struct NegotiationLog {
    rows: Vec<LogRow>,
    /// It keeps the rounds 1 + k · `stride` (`stride` a multiple of [`LogSampling::every`]; 0
    /// for none).
    stride: u64,
    max_rows: usize,
}

impl NegotiationLog {
    /// Add `row` if its round is kept; past [`LogSampling::max_rows`] double the stride and
    /// drop the rows of the rounds no longer kept (never those of the first round, so that a
    /// log too small for one round holds that round).
    fn write(&mut self, row: LogRow) {
        let kept = |round: u64, stride: u64| stride > 0 && (round - 1).is_multiple_of(stride);
        if !kept(row.round, self.stride) {
            return;
        }
        self.rows.push(row);
        let rounds = |log: &[LogRow]| (log.first().map(|r| r.round), log.last().map(|r| r.round));
        while self.rows.len() > self.max_rows && matches!(rounds(&self.rows), (Some(a), Some(b)) if a != b) {
            self.stride *= 2;
            let stride = self.stride;
            self.rows.retain(|r| kept(r.round, stride));
        }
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

/// The least price of the offers covering each flow, for pricing many flows on the same offers
/// (a pump's offer curve on its upstream neighbours' offers): the valid offers by flow, each
/// with the least price of it and of those of more flow, so that a flow's price is found in
/// O(log n) rather than by a pass over all the offers.
struct PriceLadder {
    /// (flow m³/h, the least price of the offers of at least this flow), by flow.
    rungs: Vec<(f64, f64)>,
}

impl PriceLadder {
    fn new(offers: &[(usize, Offer)]) -> Self {
        let mut rungs: Vec<(f64, f64)> = valid(offers).map(|(_, o)| (o.flow, o.price)).collect();
        rungs.sort_unstable_by(|a, b| a.0.total_cmp(&b.0));
        // The least price from each rung up, ordered as `cheapest_covering` orders prices.
        let mut least: Option<f64> = None;
        for rung in rungs.iter_mut().rev() {
            let p = least.filter(|l| l.total_cmp(&rung.1).is_le()).unwrap_or(rung.1);
            (rung.1, least) = (p, Some(p));
        }
        PriceLadder { rungs }
    }

    /// The price of the cheapest offer of at least `flow` (m³/h): that of
    /// [`cheapest_covering`] without a budget.
    fn cheapest_covering(&self, flow: f64) -> Option<f64> {
        // The rungs below `need` come first (all of them where `need` is not a number).
        let need = flow - MET;
        let first = self.rungs.partition_point(|&(q, _)| q.partial_cmp(&need).is_none_or(|o| o.is_lt()));
        self.rungs.get(first).map(|&(_, price)| price)
    }
}

/// The cheapest offer (with its seller) of at least `flow` within `budget`; of equal prices the
/// smallest flow.
fn cheapest_covering(offers: &[(usize, Offer)], flow: f64, budget: f64) -> Option<(usize, Offer)> {
    valid(offers)
        .filter(|(_, o)| o.flow >= flow - MET && o.price <= budget)
        .min_by(|a, b| a.1.price.total_cmp(&b.1.price).then(a.1.flow.total_cmp(&b.1.flow)))
        .copied()
}

/// The market's parameters as the run summary lists them.
fn parameters(p: &MarketParams) -> Vec<(String, f64)> {
    vec![
        ("bidding_rounds".into(), p.bidding_rounds as f64),
        ("scarcity".into(), p.scarcity),
        ("n_offers".into(), p.n_offers as f64),
        ("negotiation_period".into(), p.negotiation_period),
        ("d_power".into(), p.d_power),
        ("downstream_first".into(), if p.downstream_first { 1.0 } else { 0.0 }),
    ]
}

impl Controller for Market {
    fn name(&self) -> &str {
        self.agency.name()
    }

    fn parameters(&self) -> Vec<(String, f64)> {
        self.agency.parameters()
    }

    fn topology(&self) -> Topology {
        self.agency.topology()
    }

    fn control(&mut self, input: &ControlInput, bus: &mut dyn Transport) -> ControlOutput {
        let plan = self.plan.clone();
        let out = self.agency.control_with(input, bus, &|round| Some(plan.schedule.roster(round)));
        if self.agency.logics().first().is_some_and(MarketAgent::negotiated) {
            self.record(input.time);
        }
        out
    }

    fn report(&self) -> ControllerReport {
        let (ids, kinds) = (&self.plan.ids, &self.plan.kinds);
        let series = (0..ids.len())
            .filter(|&i| kinds[i] == AgentKind::Pump)
            .map(|i| (ids[i].clone(), self.sold_series[i].clone()))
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

    fn into_agency(self: Box<Self>) -> Option<Agency> {
        Box::new(self.agency).into_agency()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use agents::{Action, Bus, CostWeights, Observation};

    impl Market {
        fn bought(&self, i: usize) -> f64 {
            self.agency.logics()[i].bought()
        }

        fn sold(&self, i: usize) -> f64 {
            self.agency.logics()[i].sold()
        }
    }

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
            assert!((m.bought(i) - 0.1).abs() < 1e-9, "{} bought {}", agents.list[i].id, m.bought(i));
        }
        // each pump sells its own zone's 10 valves plus everything downstream of it
        for (k, i) in agents.pumps().enumerate() {
            let expected = 0.1 * 10.0 * (10 - k) as f64;
            assert!((m.sold(i) - expected).abs() < 1e-9, "{} sold {} ≠ {expected}", agents.list[i].id, m.sold(i));
        }
    }

    /// Messages sent in one negotiation on a chain of `pumps` pumps, 4 valves each, with every
    /// valve asking for 0.1 m³/h (and buying it); and the number of agents.
    fn messages_in_one_negotiation(pumps: usize) -> (u64, usize) {
        let (m, agents, bus) = one_negotiation_on_a_chain(pumps, 4);
        for i in agents.valves() {
            assert!((m.bought(i) - 0.1).abs() < 1e-9, "{pumps} pumps: {} bought {}", agents.list[i].id, m.bought(i));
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
            let time = k as f64 * MarketParams::default().negotiation_period;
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
        let m = Market::new(&net, &agents, MarketParams::default());
        let p1 = agents.index("pump1").unwrap();
        let mut pump1 = m.agency.logics()[p1].clone();
        for (q, dp) in [(0.0, 0.0), (0.0, 0.8), (2.0, 0.3)] {
            pump1.set_operating((q, dp));
            // pump 1 has nothing upstream: it prices on its own cost alone
            let offers = pump1.price(&pump1.priced_flows(&[0.5]), None);
            eprintln!("{q} {dp}: {offers:?}");
            assert!(!offers.is_empty(), "operating point ({q}, {dp})");
            for w in offers.windows(2) {
                assert!(w[1].flow > w[0].flow && w[1].price >= w[0].price, "{w:?}");
            }
            assert!(offers.iter().any(|o| (o.flow - 0.5).abs() < 1e-12), "an offer for exactly what was asked");
        }
    }

    #[test]
    fn a_stopped_member_of_a_parallel_set_never_undercuts_the_running_one() {
        // One zone of 3 valves fed by 2 pumps in parallel: pump 1 runs at the start-up's
        // (0.55 m³/h, 0.17 bar), pump 2 is stopped and measures the set's 0.17 bar.
        let net = hydraulics::generate::building(&hydraulics::generate::BuildingSpec::new(1, 3, 2)).unwrap();
        let agents = Agents::from_network(&net, &CostWeights::default());
        let m = Market::new(&net, &agents, MarketParams::default());
        let logic = |id: &str| m.agency.logics()[agents.index(id).unwrap()].clone();
        let (mut running, mut stopped) = (logic("zone1.pump1"), logic("zone1.pump2"));
        running.set_operating((0.55, 0.17));
        stopped.set_operating((0.0, 0.17));
        let flows = running.priced_flows(&[0.3, 1.1]);
        let (a, b) = (running.price(&flows, None), stopped.price(&flows, None));
        assert_eq!(a.len(), b.len());
        for (r, s) in a.iter().zip(&b) {
            assert!(s.price >= r.price, "flow {}: stopped {} < running {}", r.flow, s.price, r.price);
        }
        // "Keep the present pressure" (the rule of a pump of no set) would have priced 1.1 m³/h
        // far below the running pump: the stopped one's offer is that of n_max.
        assert!(b.iter().find(|o| o.flow == 1.1).unwrap().price > 2.0 * a[0].price, "{a:?} {b:?}");
        // a pump of no set is not a member
        let (booster, _) = setup();
        assert!(booster.pumps().all(|(k, _)| !in_parallel_set(&booster, k)));
    }

    #[test]
    fn the_price_ladder_gives_the_price_of_the_cheapest_covering_offer() {
        let offer = |flow, price| Offer { flow, price };
        // offers out of order, two of one flow, a falling price, and ones that are not numbers
        let offers: Vec<(usize, Offer)> =
            [(0.4, 2.0), (0.1, 3.0), (0.4, 1.5), (0.8, 1.7), (f64::NAN, 0.0), (0.6, f64::NAN), (1.2, 4.0)]
                .into_iter()
                .enumerate()
                .map(|(i, (q, p))| (i, offer(q, p)))
                .collect();
        let ladder = PriceLadder::new(&offers);
        for k in 0..=14 {
            let flow = 0.1 * k as f64;
            let expected = cheapest_covering(&offers, flow, f64::INFINITY).map(|(_, o)| o.price);
            assert_eq!(ladder.cheapest_covering(flow), expected, "flow {flow}");
        }
        assert_eq!(ladder.cheapest_covering(0.3), Some(1.5));
        assert_eq!(ladder.cheapest_covering(1.0), Some(4.0));
        assert_eq!(ladder.cheapest_covering(1.3), None);
        assert_eq!(ladder.cheapest_covering(f64::NAN), None);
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
                assert!((m.bought(valve) - 0.4).abs() < 1e-9, "{}", m.bought(valve));
            }
        }
        assert_eq!(bus.stats().refused, 0);
    }
}
