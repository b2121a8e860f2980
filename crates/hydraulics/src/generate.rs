//! Generated plants: families of networks in the booster station's pattern, built from the
//! reference station's own components (its pump, riser, valve and consumer resistance), so no
//! parameter is written twice. Documented with the `fluidmas generate` command in
//! `docs/scenarios.md` ("Generated plants").
//!
//! - [`building`]: zones stacked one above the other, the pumps in series: zone z's pump (or
//!   set of `parallel_pumps` pumps) takes suction at the top junction of zone z − 1 (the break
//!   tank for zone 1), as pump 2 of the booster station does at junction j3.
//! - [`district`]: buildings on a ring main fed from one source at a supply pressure; each
//!   building's zone-1 pumps take suction from its connection point on the ring (a meshed
//!   network: every building can be fed both ways round the ring).
//!
//! Every pump carries its non-return valve (a pump link passes forward flow only), so a set of
//! parallel pumps needs no separate check valves: a stopped pump of the set closes.

use crate::error::ModelError;
use crate::file::booster_station;
use crate::network::{LinkDef, LinkKind, Network, Node, NodeKind};
use crate::units::bar_to_metres;
use crate::valves::ControlStatus;

/// Height of one riser segment between two consumers (m): as risers 2 and 3 of the reference
/// station, whose pipe is used for every segment.
pub const RISER_STEP_M: f64 = 0.5;

/// Gauge pressure of a district's source (bar): a mains connection of 0.2 bar, enough that the
/// ring main stays above atmospheric pressure while the buildings' pumps draw their design flow
/// from it.
pub const DISTRICT_SUPPLY_PRESSURE: f64 = 0.2;

/// What a generated building is made of.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BuildingSpec {
    /// Pressure zones, stacked; one pump set each, in series.
    pub zones: usize,
    /// Consumers (valve behind a consumer resistance) per zone, one per riser segment.
    pub valves_per_zone: usize,
    /// Pumps in parallel per zone (a redundant booster set); 1 for a single pump.
    pub parallel_pumps: usize,
    /// Height of a riser segment (m).
    pub step_m: f64,
}

impl BuildingSpec {
    /// A building of `zones` × `valves_per_zone` consumers, `parallel_pumps` pumps per zone,
    /// segments of [`RISER_STEP_M`].
    pub fn new(zones: usize, valves_per_zone: usize, parallel_pumps: usize) -> Self {
        BuildingSpec { zones, valves_per_zone, parallel_pumps, step_m: RISER_STEP_M }
    }

    fn check(&self) -> Result<(), ModelError> {
        for (field, n) in
            [("zones", self.zones), ("valves_per_zone", self.valves_per_zone), ("parallel_pumps", self.parallel_pumps)]
        {
            if n == 0 {
                return Err(ModelError::new("building", field, "must be at least 1"));
            }
        }
        if !(self.step_m.is_finite() && self.step_m > 0.0) {
            return Err(ModelError::new("building", "step_m", format!("must be > 0 (m), got {}", self.step_m)));
        }
        Ok(())
    }

    /// Height of one zone (m): z_zone = valves_per_zone · step_m, from its pump's header to its
    /// top consumer.
    pub fn zone_height_m(&self) -> f64 {
        self.valves_per_zone as f64 * self.step_m
    }

    /// A zone its pump cannot lift is refused: the zone's height must not exceed the pump's
    /// shut-off head at its highest speed, H₀ = Δp(0, n_max) / (ρ g) (m), or the top consumers
    /// sit above the head the pump can hold even at zero flow (below atmospheric pressure in
    /// every state).
    fn check_lift(&self, pump: &LinkKind) -> Result<(), ModelError> {
        let LinkKind::Pump(pump) = pump else { unreachable!("the reference pump is a pump") };
        let shutoff_m = bar_to_metres(pump.shutoff_head(pump.speed_max));
        let height_m = self.zone_height_m();
        if height_m > shutoff_m {
            let most = (shutoff_m / self.step_m).floor();
            return Err(ModelError::new(
                "building",
                "valves_per_zone",
                format!(
                    "{} consumers of {} m each make a zone {height_m:.2} m tall, above its pump's shut-off head \
                     at full speed ({shutoff_m:.2} m): the top consumers cannot be fed; use more zones with fewer \
                     consumers each (at most {most} per zone)",
                    self.valves_per_zone, self.step_m
                ),
            ));
        }
        Ok(())
    }

    /// Consumers that draw through one pump of zone 1 at most: all of the building's, shared
    /// by its parallel pumps.
    pub fn consumers_per_pump(&self) -> f64 {
        (self.zones * self.valves_per_zone) as f64 / self.parallel_pumps as f64
    }
}

/// The reference station's components, taken from its network.
struct Parts {
    pump: LinkKind,
    riser: LinkKind,
    valve: LinkKind,
    consumer: LinkKind,
    /// Water-column inertance of the riser pipe per metre (bar·s/(m³/h)/m).
    riser_inertance_per_m: f64,
}

impl Parts {
    fn reference() -> Self {
        let reference = booster_station();
        let part = |id: &str| -> &crate::network::Link {
            &reference.links[reference.link(id).expect("the reference station has it")]
        };
        // Riser 2 is a DN25 pipe rising 0.5 m, its length its height step.
        let riser = part("riser2");
        let rise = reference.nodes[riser.to].elevation - reference.nodes[riser.from].elevation;
        Parts {
            pump: part("pump1").kind.clone(),
            riser_inertance_per_m: riser.kind.inertance() / rise,
            riser: riser.kind.clone(),
            valve: part("valve1").kind.clone(),
            consumer: part("consumer1").kind.clone(),
        }
    }

    /// The riser pipe (DN25, its loss coefficient), `length` m long: inertance per metre × length.
    fn pipe(&self, length: f64) -> LinkKind {
        let LinkKind::Pipe(mut pipe) = self.riser.clone() else { unreachable!("the reference riser is a pipe") };
        pipe.inertance = self.riser_inertance_per_m * length;
        LinkKind::Pipe(pipe)
    }
}

/// Nodes and links of a plant being built.
struct Builder {
    parts: Parts,
    nodes: Vec<Node>,
    links: Vec<LinkDef>,
}

impl Builder {
    fn node(&mut self, id: String, elevation: f64, kind: NodeKind) -> String {
        self.nodes.push(Node { id: id.clone(), elevation, kind });
        id
    }

    fn junction(&mut self, id: String, elevation: f64) -> String {
        self.node(id, elevation, NodeKind::Junction { demand: 0.0, emitter: 0.0 })
    }

    fn link(&mut self, id: String, from: &str, to: &str, kind: LinkKind) {
        self.links.push(LinkDef {
            id,
            from: from.into(),
            to: to.into(),
            kind,
            initial_setting: 1.0,
            initial_status: ControlStatus::Active,
        });
    }

    /// A builder for `spec`'s plant: its components, once `spec` is found buildable.
    fn for_spec(spec: &BuildingSpec) -> Result<Self, ModelError> {
        spec.check()?;
        let parts = Parts::reference();
        spec.check_lift(&parts.pump)?;
        Ok(Builder { parts, nodes: Vec::new(), links: Vec::new() })
    }

    /// A building whose zone-1 pumps draw from `suction` (at elevation `z0`); ids start with
    /// `prefix` (`""` or `"b2."`).
    fn building(&mut self, spec: &BuildingSpec, prefix: &str, suction: &str, z0: f64) {
        let mut upstream = suction.to_string();
        let mut z = z0;
        for zone in 1..=spec.zones {
            let zp = format!("{prefix}zone{zone}");
            let header = self.junction(format!("{zp}.header"), z);
            for k in 1..=spec.parallel_pumps {
                let id = if spec.parallel_pumps == 1 { format!("{zp}.pump") } else { format!("{zp}.pump{k}") };
                self.link(id, &upstream, &header, self.parts.pump.clone());
            }
            let mut at = header;
            for v in 1..=spec.valves_per_zone {
                z += spec.step_m;
                let j = self.junction(format!("{zp}.j{v}"), z);
                let tap = self.junction(format!("{zp}.tap{v}"), z);
                let out = self.node(format!("{zp}.out{v}"), z, NodeKind::Outlet);
                self.link(format!("{zp}.riser{v}"), &at, &j, self.parts.pipe(spec.step_m));
                self.link(format!("{zp}.valve{v}"), &j, &tap, self.parts.valve.clone());
                self.link(format!("{zp}.consumer{v}"), &tap, &out, self.parts.consumer.clone());
                at = j;
            }
            upstream = at;
        }
    }

    fn finish(self, name: String) -> Result<Network, ModelError> {
        Network::new(name, self.nodes, self.links)
    }
}

/// A building: `spec.zones` zones stacked above a break tank (`tank`, z = 0), the pumps in
/// series. Zone z has its pump `zoneZ.pump` (or `zoneZ.pump1` … `zoneZ.pumpK` in parallel)
/// into `zoneZ.header`, then per consumer v a riser segment `zoneZ.riserV` up to `zoneZ.jV`,
/// the valve `zoneZ.valveV` and the consumer resistance `zoneZ.consumerV` into the outlet
/// `zoneZ.outV`. The next zone's pumps take suction at the zone's top junction.
pub fn building(spec: &BuildingSpec) -> Result<Network, ModelError> {
    let mut b = Builder::for_spec(spec)?;
    let tank = b.node("tank".into(), 0.0, NodeKind::Reservoir { pressure: 0.0 });
    b.building(spec, "", &tank, 0.0);
    let BuildingSpec { zones, valves_per_zone: v, parallel_pumps: k, .. } = *spec;
    let name = if k == 1 { format!("building_{zones}x{v}") } else { format!("building_{zones}x{v}_k{k}") };
    b.finish(name)
}

/// A district: `buildings` buildings (each as [`building`], ids prefixed `bB.`) on a ring main
/// fed from the reservoir `source` (z = 0, [`DISTRICT_SUPPLY_PRESSURE`]). The feed pipe
/// `main.feed` runs from the source to the ring's node `main.n1`; ring pipe `main.pipeB` joins
/// `main.nB` to the next node, the last one closing the ring back to `main.n1`; building B's
/// zone-1 pumps draw from `main.nB`. The main's pipes are the riser pipe, 5 m long each; the
/// main is sized for the booster station's design flow of 3 m³/h, so a district's demands are
/// scaled to its whole number of consumers (`fluidmas generate` does).
pub fn district(buildings: usize, spec: &BuildingSpec) -> Result<Network, ModelError> {
    if buildings < 2 {
        return Err(ModelError::new(
            "district",
            "buildings",
            format!("a ring main needs at least 2 buildings, got {buildings}"),
        ));
    }
    const MAIN_SEGMENT_M: f64 = 5.0;
    let mut b = Builder::for_spec(spec)?;
    let source = b.node("source".into(), 0.0, NodeKind::Reservoir { pressure: DISTRICT_SUPPLY_PRESSURE });
    let ring: Vec<String> = (1..=buildings).map(|n| b.junction(format!("main.n{n}"), 0.0)).collect();
    let main = b.parts.pipe(MAIN_SEGMENT_M);
    b.link("main.feed".into(), &source, &ring[0], main.clone());
    for n in 0..buildings {
        b.link(format!("main.pipe{}", n + 1), &ring[n], &ring[(n + 1) % buildings], main.clone());
    }
    for (n, connection) in ring.iter().enumerate() {
        b.building(spec, &format!("b{}.", n + 1), connection, 0.0);
    }
    let BuildingSpec { zones, valves_per_zone: v, parallel_pumps: k, .. } = *spec;
    let name = if k == 1 {
        format!("district_{buildings}x{zones}x{v}")
    } else {
        format!("district_{buildings}x{zones}x{v}_k{k}")
    };
    b.finish(name)
}

/// A chain of `pumps` pumps in series from a break tank, each feeding a riser with
/// `valves_per_pump` consumers, every riser segment lifting `step_m` metres: a [`building`] of
/// `pumps` zones, named `booster_chain_PxV`.
pub fn booster_chain(pumps: usize, valves_per_pump: usize, step_m: f64) -> Network {
    let spec = BuildingSpec { zones: pumps, valves_per_zone: valves_per_pump, parallel_pumps: 1, step_m };
    let mut net = building(&spec).expect("a generated chain is valid");
    net.name = format!("booster_chain_{pumps}x{valves_per_pump}");
    net
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{HydraulicState, Solver, mass_imbalance};

    /// The steady state with every pump at full speed and every valve at `opening`.
    fn steady(net: &Network, opening: f64) -> HydraulicState {
        let mut settings = net.initial_settings();
        for (k, _) in net.valves().collect::<Vec<_>>() {
            settings[k] = opening;
        }
        let mut state = HydraulicState::cold(net);
        Solver::new(net).solve_steady(net, &settings, &mut state).unwrap();
        state
    }

    /// Mass balance, every consumer served, no junction below atmospheric pressure or above
    /// `max_bar`, every pump delivering.
    fn assert_sensible(net: &Network, state: &HydraulicState, max_bar: f64) {
        assert!(mass_imbalance(net, &state.flows) < 1e-9, "{}", mass_imbalance(net, &state.flows));
        for (k, _) in net.valves() {
            assert!(state.flows[k] > 0.01, "{} delivers {}", net.links[k].id, state.flows[k]);
        }
        for (i, n) in net.nodes.iter().enumerate() {
            let p = n.pressure(state.heads[i]);
            assert!((0.0..max_bar).contains(&p), "{} at {p} bar", n.id);
        }
        for (k, _) in net.pumps() {
            assert!(state.flows[k] > 0.01, "{} delivers {}", net.links[k].id, state.flows[k]);
        }
    }

    #[test]
    fn a_building_has_its_pumps_and_valves_with_readable_ids_and_solves() {
        let net = building(&BuildingSpec::new(3, 4, 1)).unwrap();
        assert_eq!(net.name, "building_3x4");
        assert_eq!(net.pumps().count(), 3);
        assert_eq!(net.valves().count(), 12);
        for id in ["zone1.pump", "zone3.pump", "zone2.valve4", "zone3.riser1", "zone1.consumer2"] {
            assert!(net.link(id).is_some(), "{id}");
        }
        // Zone 2's pump draws at the top of zone 1, 4 × 0.5 m up.
        let p2 = &net.links[net.link("zone2.pump").unwrap()];
        assert_eq!(net.nodes[p2.from].id, "zone1.j4");
        assert_eq!(net.nodes[p2.from].elevation, 2.0);
        // 0.1 open: about 0.3 m³/h a consumer, 3.6 m³/h through zone 1's pump.
        let state = steady(&net, 0.1);
        assert_sensible(&net, &state, 3.0);
        let through = |id: &str| state.flows[net.link(id).unwrap()];
        let zone = |z: usize| (1..=4).map(|v| through(&format!("zone{z}.valve{v}"))).sum::<f64>();
        assert!((through("zone1.pump") - (zone(1) + zone(2) + zone(3))).abs() < 1e-9);
        assert!((through("zone3.pump") - zone(3)).abs() < 1e-9);
    }

    #[test]
    fn parallel_pumps_share_their_zone_equally() {
        let net = building(&BuildingSpec::new(2, 3, 3)).unwrap();
        assert_eq!(net.pumps().count(), 6);
        assert_eq!(net.valves().count(), 6);
        let state = steady(&net, 0.2);
        assert_sensible(&net, &state, 3.0);
        for z in 1..=2 {
            let q: Vec<f64> = (1..=3).map(|k| state.flows[net.link(&format!("zone{z}.pump{k}")).unwrap()]).collect();
            assert!(q.iter().all(|&x| (x - q[0]).abs() < 1e-9 && x > 0.05), "zone {z}: {q:?}");
        }
    }

    #[test]
    fn a_district_is_a_ring_main_that_feeds_every_building() {
        let net = district(4, &BuildingSpec::new(2, 3, 1)).unwrap();
        assert_eq!(net.name, "district_4x2x3");
        assert_eq!(net.pumps().count(), 8);
        assert_eq!(net.valves().count(), 24);
        assert!(net.link("b4.zone2.valve3").is_some());
        // A ring: as many pipes on the main as connection points, so it holds one loop.
        let ring = net.links.iter().filter(|l| l.id.starts_with("main.pipe")).count();
        assert_eq!(ring, 4);
        // 0.04 open: about 0.12 m³/h a consumer, 2.9 m³/h through the feed, its design flow.
        let state = steady(&net, 0.04);
        assert_sensible(&net, &state, 3.0);
        // What the feed brings in is what the buildings' zone-1 pumps take out of the ring.
        let feed = state.flows[net.link("main.feed").unwrap()];
        let drawn: f64 = (1..=4).map(|b| state.flows[net.link(&format!("b{b}.zone1.pump")).unwrap()]).sum();
        assert!((feed - drawn).abs() < 1e-9, "{feed} vs {drawn}");
        // Buildings 2 and 4 sit symmetrically about the feed point: fed half each way round.
        let (p1, p4) = (state.flows[net.link("main.pipe1").unwrap()], state.flows[net.link("main.pipe4").unwrap()]);
        assert!(p1 > 0.0 && p4 < 0.0 && (p1 + p4).abs() < 1e-6, "{p1}, {p4}");
        // Every consumer closed: the ring carries nothing and still solves (a loop of pipes
        // at zero flow).
        let closed = steady(&net, 0.0);
        let main = net.links.iter().enumerate().filter(|(_, l)| l.id.starts_with("main."));
        let largest = main.map(|(k, _)| closed.flows[k].abs()).fold(0.0, f64::max);
        assert!(largest < 1e-3, "{largest} m³/h on the main");
    }

    #[test]
    fn empty_families_are_refused_by_name() {
        let e = building(&BuildingSpec::new(0, 4, 1)).unwrap_err();
        assert_eq!((e.component.as_str(), e.field.as_str()), ("building", "zones"));
        let e = building(&BuildingSpec::new(2, 4, 0)).unwrap_err();
        assert_eq!(e.field, "parallel_pumps");
        let e = district(1, &BuildingSpec::new(2, 4, 1)).unwrap_err();
        assert_eq!((e.component.as_str(), e.field.as_str()), ("district", "buildings"));
    }

    #[test]
    fn a_zone_taller_than_its_pump_can_lift_is_refused() {
        // The reference pump holds 8.16 m at zero flow, full speed: 16 consumers of 0.5 m make
        // an 8 m zone (allowed), 17 make 8.5 m (refused), in a building and in a district.
        let shutoff_m = match &Parts::reference().pump {
            LinkKind::Pump(p) => bar_to_metres(p.shutoff_head(p.speed_max)),
            _ => unreachable!(),
        };
        assert!((shutoff_m - 8.1602).abs() < 1e-3, "{shutoff_m}");
        assert_eq!(BuildingSpec::new(3, 16, 1).zone_height_m(), 8.0);
        let tallest = building(&BuildingSpec::new(1, 16, 1)).unwrap();
        let top = &tallest.nodes[tallest.node("zone1.j16").unwrap()];
        assert!((top.elevation - 8.0).abs() < 1e-12);
        let e = building(&BuildingSpec::new(20, 17, 1)).unwrap_err();
        assert_eq!((e.component.as_str(), e.field.as_str()), ("building", "valves_per_zone"));
        for part in ["8.50 m tall", "8.16 m", "use more zones with fewer consumers each", "at most 16 per zone"] {
            assert!(e.message.contains(part), "{part} in {}", e.message);
        }
        let e = district(3, &BuildingSpec::new(1, 17, 1)).unwrap_err();
        assert_eq!(e.field, "valves_per_zone");
        // Smaller steps allow more consumers: 81 of 0.1 m = 8.1 m.
        let steps = BuildingSpec { step_m: 0.1, ..BuildingSpec::new(1, 81, 1) };
        assert!(building(&steps).is_ok());
        assert!(building(&BuildingSpec { valves_per_zone: 82, ..steps }).is_err());
    }

    #[test]
    fn generation_is_deterministic() {
        assert_eq!(building(&BuildingSpec::new(3, 4, 2)).unwrap(), building(&BuildingSpec::new(3, 4, 2)).unwrap());
        assert_eq!(
            district(3, &BuildingSpec::new(1, 2, 1)).unwrap(),
            district(3, &BuildingSpec::new(1, 2, 1)).unwrap()
        );
    }

    #[test]
    fn a_large_chain_solves_with_every_pump_running() {
        let net = booster_chain(10, 10, 0.05);
        assert_eq!(net.name, "booster_chain_10x10");
        assert_eq!(net.pumps().count(), 10);
        assert_eq!(net.valves().count(), 100);
        // 0.02 open: about 0.04 m³/h each, 4 m³/h in all, within one GF80.
        let state = steady(&net, 0.02);
        assert!(mass_imbalance(&net, &state.flows) < 1e-9);
        // The reference riser loses 0.1 bar per segment at these flows, more than a pump adds
        // over ten segments: each zone's first valves are served, its last may be dry (no
        // pressure left), and nothing flows back in from an outlet.
        for z in 1..=10 {
            let first = net.link(&format!("zone{z}.valve1")).unwrap();
            assert!(state.flows[first] > 0.01, "zone {z}'s first valve is served");
        }
        for (k, l) in net.links.iter().enumerate() {
            if matches!(net.nodes[l.to].kind, NodeKind::Outlet) {
                assert!(state.flows[k] >= 0.0, "{} flows back", l.id);
            }
        }
        assert!(net.pumps().all(|(k, _)| state.flows[k] > 0.5), "every pump delivers");
    }
}
