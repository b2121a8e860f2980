use hydraulics::*;
fn main() {
    let net = load_network("../../data/networks/booster_station.toml").unwrap();
    let mut rng: u64 = 12345;
    let mut next = || { rng ^= rng << 13; rng ^= rng >> 7; rng ^= rng << 17; (rng >> 11) as f64 / (1u64 << 53) as f64 };
    let (mut fails, mut maxit, mut total, mut negs) = (0, 0, 0, 0);
    let mut hist = [0usize; 8];
    let n = 10000;
    for case in 0..n {
        let mut s = net.initial_settings();
        for (k, _) in net.pumps().collect::<Vec<_>>() { let r = next(); s[k] = if r < 0.2 { 0.0 } else { 0.4 + 0.6 * next() }; }
        for (k, _) in net.valves().collect::<Vec<_>>() { let r = next(); s[k] = if r < 0.125 { 0.0 } else if r < 0.25 { 1.0 } else { next() }; }
        let mut st = HydraulicState::cold(&net);
        match Solver::new(&net).solve_steady(&net, &s, &mut st) {
            Ok(stats) => { maxit = maxit.max(stats.iterations); total += stats.iterations; hist[(stats.iterations / 10).min(7)] += 1;
                if net.pumps().any(|(k, _)| st.flows[k] < 0.0) { negs += 1; } }
            Err(e) => { fails += 1; if fails < 5 { println!("case {case}: {e} {:?}", s); } }
        }
    }
    println!("fails {fails} neg {negs} max iterations {maxit} mean {:.1} hist(by 10) {:?}", total as f64 / (n - fails) as f64, hist);
}
