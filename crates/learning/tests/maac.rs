//! MAAC on a task whose optimum is known, determinism, and exact resumption.

use candle_core::{Device, Tensor};
use learning::env::{EnvError, Outcome, Task};
use learning::maac::MaacConfig;
use learning::maac::nets::greedy;
use learning::maac::train::{TrainError, Trainer};

/// A one-shot two-agent coordination game: both get R[a₁][a₂]. Three equilibria: the optimum
/// (0, 0) pays 1, (1, 1) and (2, 2) pay 0.6; miscoordination pays nothing or costs. With `fixed`
/// it pays that whatever the agents do (for what training does with numbers that are not finite).
#[derive(Debug, Clone)]
struct CoordinationGame {
    obs: [f32; 2],
    fixed: Option<f64>,
}

const PAYOFF: [[f64; 3]; 3] = [[1.0, -0.2, 0.0], [-0.2, 0.6, 0.0], [0.0, 0.0, 0.6]];

impl Task for CoordinationGame {
    fn agents(&self) -> usize {
        2
    }
    fn obs_dim(&self) -> usize {
        1
    }
    fn actions(&self) -> usize {
        3
    }
    fn reset(&mut self, _seed: u64) -> Result<(), EnvError> {
        Ok(())
    }
    fn observations(&self) -> &[f32] {
        &self.obs
    }
    fn step(&mut self, a: &[usize]) -> Result<Outcome, EnvError> {
        Ok(Outcome { reward: self.fixed.unwrap_or(PAYOFF[a[0]][a[1]]), done: true, terminal: true })
    }
}

fn config(seed: u64) -> MaacConfig {
    MaacConfig {
        envs: 8,
        buffer: 4096,
        batch: 64,
        steps_per_update: 8,
        updates_per_cycle: 2,
        pi_lr: 0.0003,
        q_lr: 0.01,
        tau: 0.05,
        actor_hidden: 16,
        critic_hidden: 16,
        reward_scale: 2.0,
        seed,
        ..MaacConfig::default()
    }
}

fn trainer(seed: u64) -> Trainer<CoordinationGame> {
    let envs = vec![CoordinationGame { obs: [1.0, 1.0], fixed: None }; 8];
    Trainer::new(envs, config(seed)).unwrap()
}

fn greedy_actions(t: &Trainer<CoordinationGame>) -> Vec<u32> {
    let obs = Tensor::ones((2, 1, 1), candle_core::DType::F32, &Device::Cpu).unwrap();
    greedy(&t.maac.actors.logits(&obs).unwrap()).unwrap()
}

#[test]
fn maac_finds_the_optimum_of_a_coordination_game_for_every_seed() {
    for seed in 0..5 {
        let mut t = trainer(seed);
        for _ in 0..300 {
            t.round().unwrap();
        }
        let last: f64 = t.curve.iter().rev().take(10).map(|p| p.reward).sum::<f64>() / 10.0;
        assert_eq!(greedy_actions(&t), vec![0, 0], "seed {seed}: mean reward of the last rounds {last}");
        // the other equilibria pay at most 0.6, even played without exploration
        assert!(last > 0.6, "seed {seed}: the exploring policies play the optimum mostly: {last}");
    }
}

#[test]
fn training_is_deterministic_and_resumes_exactly() {
    let dir = std::env::temp_dir().join(format!("fluidmas-maac-test-{}", std::process::id()));
    let path = dir.join("checkpoint.safetensors");
    let mut straight = trainer(7);
    for _ in 0..40 {
        straight.round().unwrap();
    }
    let mut again = trainer(7);
    for _ in 0..20 {
        again.round().unwrap();
    }
    again.save_checkpoint(&path).unwrap();
    drop(again);
    let mut resumed = Trainer::resume(vec![CoordinationGame { obs: [1.0, 1.0], fixed: None }; 8], &path).unwrap();
    for _ in 0..20 {
        resumed.round().unwrap();
    }
    let rewards = |t: &Trainer<CoordinationGame>| t.curve.iter().map(|p| (p.reward, p.critic_loss)).collect::<Vec<_>>();
    assert_eq!(rewards(&straight), rewards(&resumed));
    let params = |t: &Trainer<CoordinationGame>| -> Vec<f32> {
        t.maac.actors.params.tensors().iter().flat_map(|x| x.flatten_all().unwrap().to_vec1::<f32>().unwrap()).collect()
    };
    assert_eq!(params(&straight), params(&resumed));
    let mut other = trainer(8);
    for _ in 0..40 {
        other.round().unwrap();
    }
    assert_ne!(rewards(&straight), rewards(&other), "another seed, another run");
    std::fs::remove_dir_all(&dir).ok();
}

/// The error of the first round that fails within `rounds`, that round and the transitions
/// stored by then.
fn first_failure<T: Task + Clone>(task: T, config: MaacConfig, rounds: usize) -> (usize, TrainError, usize) {
    let mut t = Trainer::new(vec![task; 8], config).unwrap();
    for k in 0..rounds {
        if let Err(e) = t.round() {
            return (k, e, t.buffer.len());
        }
    }
    panic!("no round of {rounds} failed");
}

#[test]
fn a_nan_reward_or_observation_stops_training_before_it_reaches_the_buffer() {
    let fixed = |obs, reward| CoordinationGame { obs, fixed: Some(reward) };
    let (round, e, stored) = first_failure(fixed([1.0, 1.0], f64::NAN), config(1), 5);
    assert_eq!((round, stored), (0, 0));
    assert!(matches!(e, TrainError::NotFinite { round: 0, what: "reward", value } if value.is_nan()), "{e}");
    // beyond f32, the buffer's precision: infinite there
    let (_, e, _) = first_failure(fixed([1.0, 1.0], 1e300), config(1), 5);
    assert!(matches!(e, TrainError::NotFinite { what: "reward", .. }), "{e}");
    let (round, e, stored) = first_failure(fixed([1.0, f32::NAN], 0.5), config(1), 5);
    assert_eq!((round, stored), (0, 0));
    assert!(matches!(e, TrainError::NotFinite { what: "observation", .. }), "{e}");
    assert!(e.to_string().contains("observation is NaN"), "{e}");
}

#[test]
fn a_loss_that_is_not_finite_stops_training_with_an_error() {
    // Steps of 10³⁰ throw the networks' weights out of f32's range: the losses of the next
    // update are not finite. The first update cycle (two updates) falls due in round 7, when 8
    // rounds of 8 transitions fill a batch of 64; measured: its policy loss is NaN.
    let diverging = MaacConfig { pi_lr: 1e30, q_lr: 1e30, ..config(1) };
    let (round, e, _) = first_failure(CoordinationGame { obs: [1.0, 1.0], fixed: None }, diverging, 20);
    assert_eq!(round, 7, "{e}");
    assert!(
        matches!(e, TrainError::NotFinite { what: "critic loss" | "policy loss", value, .. } if !value.is_finite()),
        "{e}"
    );
}
