//! The market's round schedule: one negotiation (paper Algorithm 1) as a fixed sequence of
//! message rounds, the same for every agent, derived from the plant's structure alone (which
//! agent buys from which, and in what order), so that each agent knows in which rounds it asks,
//! answers, accepts or hears of a sale without anyone telling it.
//!
//! A negotiation is `bidding_rounds` repetitions of one bidding round; a bidding round is one
//! **turn** per buyer with upstream neighbours, in the buying order. A turn is:
//! 1. for each of the buyer's upstream neighbours s in turn, an **ask** b → s: a round for the
//!    request, then the rounds of the asks s makes before it can price (below), then a round
//!    for s's offers back;
//! 2. a round for the buyer's acceptance of the best offer (the seller books the sale);
//! 3. as many rounds as the longest chain of curve holders below any of its sellers, in which a
//!    pump that sold, or whose held curves went stale, tells the pumps holding its curve
//!    (`stale`), so that every curve is current before the next turn.
//!
//! The asks a pump makes before it answers: asked by a valve, one ask of each of its upstream
//! neighbours for the flows it prices (a forward); asked by a pump, one ask of each for its
//! offer curve, made only when it holds none that is current. Every ask has its rounds whether
//! it is made or not, so the schedule is the depth-first exchange of the in-process negotiation
//! with each message in a round of its own: the messages go out in the same order.
//!
//! Rounds per bidding round: Σ over turns of (Σ over the buyer's sellers s of L(s)) + 1 + the
//! stale chain's length, with L(s) = 2 + Σ over s's upstream neighbours u of L(u) (a pump
//! without upstream neighbours: 2). On the booster station: 22 (a valve of the upper zone 5, of
//! the lower zone 3, pump 2's purchase 3, pump 1 none); on pumps in series the count grows with
//! the square of the chain's length, on parallel sets with their width to the power of the
//! zones above.

use agents::AgentKind;

use crate::Roster;

/// Why a pump is asked for offers, which says what it does before it answers.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Purpose {
    /// A valve buys: the pump prices on fresh offers of its upstream neighbours for the flows
    /// it prices (its forwards).
    ValvePurchase,
    /// A pump buys: the pump asked prices on the curves it holds.
    PumpPurchase,
    /// A pump asked by a valve asks one hop up: priced on held curves.
    Forward,
    /// A pump asks for an upstream neighbour's offer curve, which it then holds: priced on the
    /// curves the one asked holds.
    Curve,
}

impl Purpose {
    /// Whether the one asked prices on the curves it holds (fetching them if it holds none).
    pub fn on_held_curves(self) -> bool {
        self != Purpose::ValvePurchase
    }
}

/// One ask: `asker` asks `asked` for offers.
#[derive(Debug, Clone, PartialEq)]
pub struct Ask {
    pub asker: usize,
    pub asked: usize,
    pub purpose: Purpose,
    /// The ask being served by the asker (whose `asked` is this ask's `asker`); `None` for a
    /// buyer's own.
    pub parent: Option<usize>,
    /// The turn it belongs to.
    pub turn: usize,
}

/// One buyer's turn.
#[derive(Debug, Clone, PartialEq)]
pub struct Turn {
    pub buyer: usize,
    /// Its first round (within the bidding round).
    pub start: usize,
}

/// What one round is for.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Slot {
    /// An ask's request (index into [`Schedule::asks`]).
    Request(usize),
    /// An ask's offers back.
    Offers(usize),
    /// A turn's acceptance (index into [`Schedule::turns`]).
    Accept(usize),
    /// Hop `hop` (1, 2, …) of a turn's news of a sale: a pump that sold, or whose held curves
    /// went stale in the hop before, tells the pumps holding its curve.
    Stale { turn: usize, hop: usize },
}

/// The rounds of one bidding round, and what each agent may take part in.
#[derive(Debug, Clone, PartialEq)]
pub struct Schedule {
    pub asks: Vec<Ask>,
    pub turns: Vec<Turn>,
    /// One bidding round's rounds.
    pub slots: Vec<Slot>,
    /// Each agent's upstream neighbours (its sellers).
    pub upstream: Vec<Vec<usize>>,
    /// For each of [`Self::slots`], the agents that may send in it and those that may receive
    /// (agent order).
    rosters: Vec<(Vec<usize>, Vec<usize>)>,
}

impl Schedule {
    /// The schedule of buyers in `order` with upstream neighbours `upstream` (agent order) and
    /// kinds `kinds`.
    pub fn new(order: &[usize], upstream: Vec<Vec<usize>>, kinds: &[AgentKind]) -> Self {
        let n = upstream.len();
        let mut downstream_pumps = vec![Vec::new(); n];
        for (i, sellers) in upstream.iter().enumerate() {
            if kinds[i] == AgentKind::Pump {
                for &s in sellers {
                    downstream_pumps[s].push(i);
                }
            }
        }
        // A pump may hold curves when a pump buys from it and it has sellers of its own.
        let holder: Vec<bool> = (0..n).map(|i| !downstream_pumps[i].is_empty() && !upstream[i].is_empty()).collect();
        // The longest chain of holders below each pump (the tree is fed from the source, so
        // each chain ends).
        fn chain(i: usize, below: &[Vec<usize>], holder: &[bool]) -> usize {
            below[i].iter().filter(|&&d| holder[d]).map(|&d| 1 + chain(d, below, holder)).max().unwrap_or(0)
        }
        let stale: Vec<usize> = (0..n).map(|i| chain(i, &downstream_pumps, &holder)).collect();
        let mut schedule =
            Schedule { asks: Vec::new(), turns: Vec::new(), slots: Vec::new(), upstream, rosters: Vec::new() };
        for &buyer in order {
            if schedule.upstream[buyer].is_empty() {
                continue;
            }
            let turn = schedule.turns.len();
            schedule.turns.push(Turn { buyer, start: schedule.slots.len() });
            let purpose = if kinds[buyer] == AgentKind::Valve { Purpose::ValvePurchase } else { Purpose::PumpPurchase };
            for s in schedule.upstream[buyer].clone() {
                schedule.ask(buyer, s, purpose, None, turn);
            }
            schedule.slots.push(Slot::Accept(turn));
            let cascade = schedule.upstream[buyer].iter().map(|&s| stale[s]).max().unwrap_or(0);
            schedule.slots.extend((1..=cascade).map(|hop| Slot::Stale { turn, hop }));
        }
        // The pumps the news of a sale reaches in each hop: the sellers in hop 0, then the
        // holders below those of the hop before.
        let hops = |turn: usize, hop: usize| -> Vec<bool> {
            let mut at = vec![false; n];
            for &s in &schedule.upstream[schedule.turns[turn].buyer] {
                at[s] = true;
            }
            for _ in 0..hop {
                let mut next = vec![false; n];
                for i in (0..n).filter(|&i| at[i]) {
                    for &d in downstream_pumps[i].iter().filter(|&&d| holder[d]) {
                        next[d] = true;
                    }
                }
                at = next;
            }
            at
        };
        let members = |at: Vec<bool>| (0..n).filter(|&i| at[i]).collect::<Vec<usize>>();
        let rosters = schedule
            .slots
            .iter()
            .map(|&slot| match slot {
                Slot::Request(a) => (vec![schedule.asks[a].asker], vec![schedule.asks[a].asked]),
                Slot::Offers(a) => (vec![schedule.asks[a].asked], vec![schedule.asks[a].asker]),
                Slot::Accept(t) => {
                    let buyer = schedule.turns[t].buyer;
                    let mut sellers = schedule.upstream[buyer].clone();
                    sellers.sort_unstable();
                    (vec![buyer], sellers)
                }
                Slot::Stale { turn, hop } => (members(hops(turn, hop - 1)), members(hops(turn, hop))),
            })
            .collect();
        schedule.rosters = rosters;
        schedule
    }

    /// The agents that may send in round `round` of a negotiation, and those that may receive
    /// (agent order): an ask's asker and the one asked, a buyer and its sellers, the pumps a
    /// sale's news reaches in a stale round's hop and those it reaches in the next.
    pub fn roster(&self, round: usize) -> Roster<'_> {
        let (senders, receivers) = &self.rosters[round % self.rosters.len()];
        Roster { senders, receivers }
    }

    /// Add the rounds of `asker` asking `asked`, and of the asks it makes before it answers.
    fn ask(&mut self, asker: usize, asked: usize, purpose: Purpose, parent: Option<usize>, turn: usize) {
        let index = self.asks.len();
        self.asks.push(Ask { asker, asked, purpose, parent, turn });
        self.slots.push(Slot::Request(index));
        let next = if purpose.on_held_curves() { Purpose::Curve } else { Purpose::Forward };
        for u in self.upstream[asked].clone() {
            self.ask(asked, u, next, Some(index), turn);
        }
        self.slots.push(Slot::Offers(index));
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use agents::Agents;

    #[test]
    fn the_booster_station_negotiates_in_22_rounds_without_stale_rounds() {
        let (net, agents) = agents::booster_station();
        let kinds: Vec<AgentKind> = agents.list.iter().map(|a| a.kind).collect();
        let depth = agents.depths(&net);
        let mut order: Vec<usize> = (0..agents.len()).collect();
        order.sort_by_key(|&i| (std::cmp::Reverse(depth[i]), i));
        let s = Schedule::new(&order, agents.upstream_pumps(&net), &kinds);
        assert_eq!(s.slots.len(), 22, "{:?}", s.slots);
        assert!(!s.slots.iter().any(|x| matches!(x, Slot::Stale { .. })), "two pumps in series: no pump holds a curve");
        assert_eq!(s.turns.len(), 6, "every agent but pump 1 buys");
    }

    #[test]
    fn on_a_generated_chain_of_four_pumps_the_middle_pumps_hold_curves_and_hear_of_sales() {
        let net = hydraulics::generate::booster_chain(4, 1, 0.05);
        let agents = Agents::from_network(&net, &agents::CostWeights::default());
        let kinds: Vec<AgentKind> = agents.list.iter().map(|a| a.kind).collect();
        let order: Vec<usize> = (0..agents.len()).collect();
        let s = Schedule::new(&order, agents.upstream_pumps(&net), &kinds);
        let pumps: Vec<usize> = agents.pumps().collect();
        // Pumps 2 and 3 have a pump above and one below: they may hold curves. When pump 1
        // sells to pump 2, the news goes to pump 2, then from pump 2 to pump 3.
        let turn = s.turns.iter().position(|t| t.buyer == pumps[1]).unwrap();
        let stale: Vec<usize> =
            (0..s.slots.len()).filter(|&r| matches!(s.slots[r], Slot::Stale { turn: t, .. } if t == turn)).collect();
        let rosters: Vec<(&[usize], &[usize])> =
            stale.iter().map(|&r| (s.roster(r).senders, s.roster(r).receivers)).collect();
        assert_eq!(rosters, [(&pumps[0..1], &pumps[1..2]), (&pumps[1..2], &pumps[2..3])]);
        // the top valve's ask: its pump, forwarded to pump 3, which fetches pump 2's curve,
        // which fetches pump 1's: 2 + (2 + (2 + 2)) rounds, then the acceptance
        let top = agents.valves().last().unwrap();
        let turn = s.turns.iter().position(|t| t.buyer == top).unwrap();
        let end = s.turns.get(turn + 1).map_or(s.slots.len(), |t| t.start);
        assert_eq!(s.slots[s.turns[turn].start..end].iter().filter(|x| !matches!(x, Slot::Stale { .. })).count(), 9);
    }

    #[test]
    fn on_a_generated_building_of_20_zones_in_series_the_rounds_grow_with_the_square_of_the_chain_each_for_two_agents()
    {
        let net = hydraulics::generate::building(&hydraulics::generate::BuildingSpec::new(20, 4, 1)).unwrap();
        let agents = Agents::from_network(&net, &agents::CostWeights::default());
        let kinds: Vec<AgentKind> = agents.list.iter().map(|a| a.kind).collect();
        let depth = agents.depths(&net);
        let mut order: Vec<usize> = (0..agents.len()).collect();
        order.sort_by_key(|&i| (std::cmp::Reverse(depth[i]), i));
        let s = Schedule::new(&order, agents.upstream_pumps(&net), &kinds);
        let stale = s.slots.iter().filter(|x| matches!(x, Slot::Stale { .. })).count();
        // Σ over the zones k = 1 … 20 of 4 valves × (2k + 1 + the 19 − k holders below pump k
        // up to k = 18), and the pumps' purchases: 2,444 + 570
        assert_eq!((s.slots.len(), stale), (3014, 855));
        let longest = s.rosters.iter().map(|(from, to)| from.len() + to.len()).max().unwrap_or(0);
        assert!(longest <= 2, "a round concerns two agents, or a buyer and its sellers: {longest}");
        assert!(s.rosters.iter().all(|(from, _)| from.len() == 1), "one sender a round on a chain");
    }
}
