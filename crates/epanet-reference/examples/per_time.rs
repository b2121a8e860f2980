//! One network, EPANET against fluidmas, time by time: each time's verdict, worst head and worst
//! flow, and EPANET's link states — to find where a disagreement starts.
//!
//! ```sh
//! cargo run --release -p epanet-reference --example per_time -- data/networks/epanet/valve-pbv.inp
//! ```

use epanet_reference::{Reference, ReferenceError, Tolerance, Trajectory, compare, fluidmas_run};

/// The one time `t` of a trajectory.
fn at(run: &Trajectory, t: usize) -> Trajectory {
    Trajectory {
        times_s: run.times_s[t..=t].to_vec(),
        node_ids: run.node_ids.clone(),
        link_ids: run.link_ids.clone(),
        heads_m: run.heads_m[t..=t].to_vec(),
        flows_m3h: run.flows_m3h[t..=t].to_vec(),
    }
}

fn main() -> Result<(), ReferenceError> {
    let epanet = Reference::load()?;
    for path in std::env::args().skip(1) {
        let reference = epanet.run(&path)?;
        let fluidmas = fluidmas_run(&path)?;
        let (r, f) = (&reference.trajectory, &fluidmas);
        println!("{path}\n  EPANET times   {:?}\n  fluidmas times {:?}", r.times_s, f.times_s);
        for t in 0..r.times_s.len().min(f.times_s.len()) {
            print!("  t = {} s: {}", r.times_s[t], compare(&at(r, t), &at(f, t), Tolerance::ISSUE_18));
            let states: Vec<String> =
                r.link_ids.iter().zip(&reference.statuses[t]).map(|(id, state)| format!("{id} {state:?}")).collect();
            println!("    EPANET: {}", states.join(", "));
        }
    }
    Ok(())
}
