//! Benchmark [issue targets: DMPC's and the market's per-agent compute within 2× from 7 to 100
//! agents; MPC's step at 50 agents ≤ 100 ms median]: DMPC's (plant-wide, and over each agent's
//! neighbourhood: `dmpc:neighbourhood=1`, docs/mpc.md), MPC's and the market's compute per
//! agent per control step — the median wall time of a control step over the number of agents —
//! on the booster station (7 agents) and generated buildings of 5, 10 and 20 zones × 4 consumers
//! (25, 50, 100 agents), `DURATION` s each (default 60) of the day profile from 750 s, one run at
//! a time (DMPC and MPC on a surrogate trained for each building first, as `fluidmas sweep scale`
//! does). Prints a table per controller, the ratio max / min of DMPC's and the market's per-agent
//! compute (each DMPC mode's), and MPC's median step at 50 agents.
//!
//! Run: `cargo bench -p experiments --bench scale` (`DURATION=20` for a shorter one).

use experiments::scale::{Options, Plant, ScaleRow, Status, scale_sweep};

/// The plant size of the MPC target (the 10 × 4 building), and the target (ms).
const MPC_AGENTS: usize = 50;
const MPC_TARGET_MS: f64 = 100.0;

fn main() {
    let duration = std::env::var("DURATION").ok().and_then(|d| d.parse().ok()).unwrap_or(60.0);
    let options = Options {
        plants: ["booster", "5x4", "10x4", "20x4"].iter().map(|p| Plant::parse(p).expect("valid")).collect(),
        controllers: ["dmpc:neighbourhood=0", "dmpc:neighbourhood=1", "mpc", "market"].map(String::from).to_vec(),
        duration,
        ..Options::default()
    };
    let out = std::env::temp_dir().join(format!("fluidmas-bench-scale-{}", std::process::id()));
    let started = std::time::Instant::now();
    let results = scale_sweep(&options, &out, &mut |p| eprintln!("[{}/{}] {}", p.done, p.total, p.next)).expect("runs");
    let _ = std::fs::remove_dir_all(&out);
    println!(
        "scale: {duration} s per run, {:.1} s in all (surrogate training included)",
        started.elapsed().as_secs_f64()
    );
    for controller in &options.controllers {
        let rows: Vec<&ScaleRow> = results.rows.iter().filter(|r| &r.controller == controller).collect();
        println!("\n{controller}: agents  median ms/step  p99 ms/step  µs/agent/step  messages/step");
        for r in &rows {
            match (r.status, r.step_ms_median, r.step_ms_p99, r.step_us_per_agent, r.messages_per_step) {
                (Status::Ran, Some(median), Some(p99), Some(per_agent), Some(messages)) => {
                    println!("{:>14} {:>15.3} {:>12.3} {:>14.2} {:>14.1}", r.agents, median, p99, per_agent, messages)
                }
                _ => println!("{:>14} {:?}: {}", r.agents, r.status, r.reason.as_deref().unwrap_or("")),
            }
        }
        if controller == "mpc" {
            match rows.iter().find(|r| r.agents == MPC_AGENTS).and_then(|r| r.step_ms_median) {
                Some(median) => {
                    let verdict = if median <= MPC_TARGET_MS { "within" } else { "NOT within" };
                    println!("mpc: median step at {MPC_AGENTS} agents {median:.2} ms ({verdict} {MPC_TARGET_MS} ms)");
                }
                None => println!("mpc: did not run at {MPC_AGENTS} agents"),
            }
            continue;
        }
        let per_agent: Vec<f64> = rows.iter().filter_map(|r| r.step_us_per_agent).collect();
        let (lo, hi) = per_agent.iter().fold((f64::INFINITY, 0.0_f64), |(a, b), &v| (a.min(v), b.max(v)));
        if per_agent.len() == rows.len() && lo > 0.0 {
            let ratio = hi / lo;
            let verdict = if ratio <= 2.0 { "within 2×" } else { "NOT within 2×" };
            println!("{controller}: per-agent compute max / min = {ratio:.2} ({verdict}, 7 → 100 agents)");
        } else {
            println!("{controller}: not every size ran; no ratio");
        }
    }
}
