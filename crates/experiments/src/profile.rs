//! Demand profiles: per-valve flow demands (m³/h) on a uniform time grid, read from and written
//! to CSV, and the generators of the standard profiles (DESIGN.md §6).
//!
//! CSV: `#` comment lines (source and generator parameters), a header `time_s,ID,ID,…`, then one
//! row per grid time, starting at 0. The demand is held from one row to the next (zero-order
//! hold), so steps are exact.

use std::path::{Path, PathBuf};

use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// Hourly demand factors of the KY4 network (University of Kentucky benchmark set, as shipped
/// with WNTR), hours 00 … 23.
pub const KY4_HOURLY_FACTORS: [f64; 24] = [
    0.33, 0.25, 0.209, 0.209, 0.259, 0.36, 0.529, 0.91, 1.2, 1.299, 1.34, 1.34, 1.32, 1.269, 1.25, 1.25, 1.279, 1.37,
    1.519, 1.7, 1.75, 1.669, 0.899, 0.479,
];

/// Demands per valve on a uniform grid.
#[derive(Debug, Clone, PartialEq)]
pub struct DemandProfile {
    /// Grid step (s).
    pub step: f64,
    /// Valve ids, one per column.
    pub valves: Vec<String>,
    /// `rows[k][j]`: demand of valve j from t = k·step (m³/h).
    pub rows: Vec<Vec<f64>>,
    /// Comment lines (without `# `): where the data comes from.
    pub notes: Vec<String>,
}

/// A profile file that cannot be used.
#[derive(Debug, thiserror::Error)]
pub enum ProfileError {
    #[error("{path}: cannot read the file: {error}")]
    Io { path: PathBuf, error: std::io::Error },
    #[error("{path}, line {line}: {message}")]
    Invalid { path: PathBuf, line: u64, message: String },
}

/// The largest demand a profile may ask of a valve (m³/h): 10⁶ m³/h (about 280 m³/s) is beyond
/// the flow of any water main, so a larger number is a mistake in the file, and it keeps every
/// cost (quadratic in the demand) finite.
pub const MAX_DEMAND_M3H: f64 = 1e6;

impl DemandProfile {
    /// Length of the profile (s).
    pub fn duration(&self) -> f64 {
        self.step * self.rows.len() as f64
    }

    /// Demands at time `t` (s): the row in force (the last one after the end).
    pub fn at(&self, t: f64) -> &[f64] {
        let k = ((t / self.step + 1e-9).floor().max(0.0) as usize).min(self.rows.len().saturating_sub(1));
        &self.rows[k]
    }

    /// Largest demand of each valve (m³/h).
    pub fn max_per_valve(&self) -> Vec<f64> {
        (0..self.valves.len()).map(|j| self.rows.iter().map(|r| r[j]).fold(0.0, f64::max)).collect()
    }

    /// The profile as CSV text: the notes as `# ` comment lines, the header, one row per grid
    /// time; an id holding a comma, a double quote, a `#` or a line break is quoted.
    pub fn to_csv(&self) -> String {
        let mut text = String::new();
        for n in &self.notes {
            text += &format!("# {n}\n");
        }
        // A writer into memory: no I/O that could fail, and every field is UTF-8 text.
        let mut w = csv::WriterBuilder::new().comment(Some(b'#')).from_writer(text.into_bytes());
        let mut write = |record: Vec<String>| w.write_record(record).expect("CSV into memory");
        write(std::iter::once("time_s".to_string()).chain(self.valves.iter().cloned()).collect());
        for (k, row) in self.rows.iter().enumerate() {
            write(
                std::iter::once(fmt_time(k as f64 * self.step)).chain(row.iter().map(|v| format!("{v:.6}"))).collect(),
            );
        }
        let bytes = w.into_inner().expect("CSV into memory");
        String::from_utf8(bytes).expect("CSV of UTF-8 fields")
    }

    /// Parse CSV text; `origin` names the source in errors.
    ///
    /// Lines starting with `#` are notes, blank lines are skipped, fields are trimmed. The
    /// header is `time_s` and then one distinct valve id per column; every demand is a number
    /// in [0, [`MAX_DEMAND_M3H`]].
    pub fn parse_csv(text: &str, origin: &Path) -> Result<Self, ProfileError> {
        let err = |line: u64, message: String| ProfileError::Invalid { path: origin.to_path_buf(), line, message };
        let mut reader = csv::ReaderBuilder::new()
            .has_headers(false)
            .flexible(true)
            .trim(csv::Trim::All)
            .comment(Some(b'#'))
            .from_reader(text.as_bytes());
        let mut notes = Vec::new();
        let mut header: Option<Vec<String>> = None;
        let mut times = Vec::new();
        let mut lines = Vec::new();
        let mut rows = Vec::new();
        let mut record = csv::StringRecord::new();
        loop {
            let start = reader.position().clone();
            let more = reader.read_record(&mut record).map_err(|e| err(start.line(), e.to_string()))?;
            // The reader skips the comment and blank lines before a record: count them, keep the notes.
            let line = start.line() + skip_comments(text.get(start.byte() as usize..).unwrap_or(""), &mut notes);
            if !more {
                break;
            }
            if record.len() == 1 && record[0].is_empty() {
                continue;
            }
            let Some(h) = &header else {
                header = Some(parse_header(&record).map_err(|message| err(line, message))?);
                continue;
            };
            if record.len() != h.len() + 1 {
                return Err(err(line, format!("expected {} values, found {}", h.len() + 1, record.len())));
            }
            let mut values = Vec::with_capacity(h.len());
            for (j, c) in record.iter().enumerate() {
                let column = if j == 0 { "time_s" } else { &h[j - 1] };
                let v: f64 = c.parse().map_err(|_| err(line, format!("column '{column}': '{c}' is not a number")))?;
                if j == 0 && !v.is_finite() {
                    return Err(err(line, format!("column 'time_s': the time must be a finite number, got {c}")));
                }
                if j > 0 && !(0.0..=MAX_DEMAND_M3H).contains(&v) {
                    return Err(err(
                        line,
                        format!(
                            "column '{column}': a demand must be a number in [0, {MAX_DEMAND_M3H:e}] m³/h, got {c}"
                        ),
                    ));
                }
                values.push(v);
            }
            times.push(values[0]);
            lines.push(line);
            rows.push(values[1..].to_vec());
        }
        let valves = header.ok_or_else(|| err(1, "no header line time_s,VALVE_ID,…".into()))?;
        if times.len() < 2 {
            return Err(err(1, "a profile needs at least two rows".into()));
        }
        if times[0] != 0.0 {
            return Err(err(lines[0], format!("column 'time_s': the first row must be at t = 0, got {}", times[0])));
        }
        let step = times[1] - times[0];
        for (k, (&t, &line)) in times.iter().zip(&lines).enumerate() {
            if step <= 0.0 || (t - k as f64 * step).abs() > 1e-6 * step.max(1.0) {
                let message = format!("column 'time_s': times must step uniformly from 0 by {step} s, got t = {t}");
                return Err(err(line, message));
            }
        }
        Ok(DemandProfile { step, valves, rows, notes })
    }

    /// Read a profile file.
    pub fn load(path: impl AsRef<Path>) -> Result<Self, ProfileError> {
        let path = path.as_ref();
        let text =
            std::fs::read_to_string(path).map_err(|error| ProfileError::Io { path: path.to_path_buf(), error })?;
        Self::parse_csv(&text, path)
    }
}

fn fmt_time(t: f64) -> String {
    let s = format!("{t:.3}");
    s.trim_end_matches('0').trim_end_matches('.').to_string()
}

/// The valve ids of a profile's header `time_s,ID,ID,…`: each one named and named once.
fn parse_header(record: &csv::StringRecord) -> Result<Vec<String>, String> {
    if record.get(0) != Some("time_s") || record.len() < 2 {
        return Err("the header must be time_s,VALVE_ID,…".into());
    }
    let mut valves: Vec<String> = Vec::with_capacity(record.len() - 1);
    for (j, id) in record.iter().enumerate().skip(1) {
        if id.is_empty() {
            return Err(format!("column {}: the header names no valve", j + 1));
        }
        if valves.iter().any(|v| v == id) {
            return Err(format!("column '{id}' appears twice; each valve has one column"));
        }
        valves.push(id.to_string());
    }
    Ok(valves)
}

/// The lines that a CSV reader skips at the start of `text` (blank lines and `#` comments):
/// their number, the comments' text appended to `notes`.
fn skip_comments(text: &str, notes: &mut Vec<String>) -> u64 {
    let mut skipped = 0;
    for line in text.split_inclusive('\n') {
        let line = line.trim_end_matches(['\n', '\r']);
        match line.strip_prefix('#') {
            Some(note) => notes.push(note.trim().to_string()),
            None if line.is_empty() => {}
            None => break,
        }
        skipped += 1;
    }
    skipped
}

/// Parameters of the 30-minute day profile (DESIGN.md §6).
#[derive(Debug, Clone, PartialEq)]
pub struct DayProfileParams {
    pub valves: Vec<String>,
    /// Simulated seconds per hour of the day (75 s: 24 h → 30 min).
    pub seconds_per_hour: f64,
    /// Grid step (s).
    pub step: f64,
    /// Peak of an average zone (m³/h).
    pub peak: f64,
    /// Per-zone scale spread: each zone × U(1 − spread, 1 + spread).
    pub zone_spread: f64,
    /// Per-zone time shift: U(−shift, +shift) hours.
    pub zone_shift_hours: f64,
    /// Short fluctuations: standard deviation (m³/h) and correlation time (s) of an AR(1) noise.
    pub noise_std: f64,
    pub noise_correlation: f64,
    /// Demands are clipped to [0, max_demand] (m³/h).
    pub max_demand: f64,
    pub seed: u64,
}

impl Default for DayProfileParams {
    fn default() -> Self {
        DayProfileParams {
            valves: (1..=5).map(|k| format!("valve{k}")).collect(),
            seconds_per_hour: 75.0,
            step: 0.5,
            peak: 0.6,
            zone_spread: 0.2,
            zone_shift_hours: 0.5,
            noise_std: 0.05,
            noise_correlation: 15.0,
            max_demand: 0.8,
            seed: 2024,
        }
    }
}

impl DayProfileParams {
    /// The day profile's parameters for `valves` with an average consumer peaking near `peak`
    /// (m³/h): the fluctuations and the clipping bound scaled with it (× peak / 0.6, the
    /// default's peak), the rest as [`DayProfileParams::default`]; the default's own numbers at
    /// `peak` = 0.6.
    pub fn scaled(valves: Vec<String>, peak: f64, seed: u64) -> Self {
        let reference = DayProfileParams::default();
        let ratio = peak / reference.peak;
        DayProfileParams {
            valves,
            peak,
            noise_std: reference.noise_std * ratio,
            max_demand: reference.max_demand * ratio,
            seed,
            ..reference
        }
    }

    /// [`DayProfileParams::scaled`] for every consumer valve of `network`, in the order of its
    /// links.
    pub fn for_network(network: &hydraulics::Network, peak: f64, seed: u64) -> Self {
        let valves = network.valves().map(|(k, _)| network.links[k].id.clone()).collect();
        Self::scaled(valves, peak, seed)
    }
}

/// The flow of the booster station's pump 1 at the day profile's peak (m³/h): its five
/// consumers at the default peak of 0.6 m³/h.
pub fn reference_pump_flow() -> f64 {
    5.0 * DayProfileParams::default().peak
}

/// The peak of an average consumer (m³/h) for a plant where `consumers_per_pump` consumers draw
/// through one pump at most: the default peak, lowered where needed so that that pump carries no
/// more than [`reference_pump_flow`] at the peak, min(0.6, 3 / consumers_per_pump).
pub fn scaled_peak(consumers_per_pump: f64) -> f64 {
    DayProfileParams::default().peak.min(reference_pump_flow() / consumers_per_pump.max(1.0))
}

/// The day profile of a generated plant: every consumer valve of `network` a column, at the
/// [`scaled_peak`] for `consumers_per_pump`, seeded (what `fluidmas generate` writes and the
/// scaling sweep runs).
pub fn plant_day_profile(network: &hydraulics::Network, consumers_per_pump: f64, seed: u64) -> DemandProfile {
    day_profile(&DayProfileParams::for_network(network, scaled_peak(consumers_per_pump), seed))
}

/// Where [`servable_plant_day_profile`] lowered a plant's peak: from and to (m³/h, an average
/// consumer's), and what constant pressure's design said of the first.
#[derive(Debug, Clone, PartialEq)]
pub struct PeakLowered {
    pub from: f64,
    pub to: f64,
    pub reason: String,
}

/// Most cuts of 10 % that [`servable_plant_day_profile`] makes to a peak (to 0.9¹⁰ ≈ 35 %).
const PEAK_CUTS: usize = 10;

/// [`plant_day_profile`], its peak lowered by 10 % at a time while constant pressure's design
/// at S = 1.0 ([`control::design::design_pressure_curves`], each valve designed for its peak on
/// the profile) finds the peaks more than a pump set delivers (a pump set short at full speed,
/// or [`control::design::DesignError::Infeasible`]), so that a generated plant's scenario is one
/// its pumps can serve: the reference pump that [`scaled_peak`] sizes the flow for lifts a zone
/// of 9 consumers (4.5 m) with little to spare, and a tall stack of such zones falls short at
/// the peak (50 zones × 9: 10 % lower). `None` where the first profile serves (every plant of
/// the scaling study and the families); a design that fails otherwise keeps the profile, for
/// the controller to report. A lowered profile says so in a note (a comment of its CSV).
pub fn servable_plant_day_profile(
    network: &hydraulics::Network,
    consumers_per_pump: f64,
    seed: u64,
) -> (DemandProfile, Option<PeakLowered>) {
    let agents = agents::Agents::from_network(network, &agents::CostWeights::default());
    let peak = scaled_peak(consumers_per_pump);
    let (mut to, mut cuts, mut reason) = (peak, 0, None);
    loop {
        let profile = day_profile(&DayProfileParams::for_network(network, to, seed));
        let design_flows = peak_design_flows(&agents, &profile);
        let short = match control::design::design_pressure_curves(network, &agents, &design_flows, false) {
            Err(infeasible @ control::design::DesignError::Infeasible { .. }) => Some(infeasible.to_string()),
            Ok(designs) => {
                let short: Vec<&str> =
                    designs.iter().filter(|(_, d)| !d.feasible).map(|(_, d)| d.pump.as_str()).collect();
                (!short.is_empty()).then(|| {
                    format!(
                        "{} pump set(s) ({}) leave valves short of their peak at full speed",
                        short.len(),
                        short.iter().take(3).copied().collect::<Vec<_>>().join(", ")
                            + if short.len() > 3 { ", …" } else { "" }
                    )
                })
            }
            Err(_) => None,
        };
        match short {
            Some(short) if cuts < PEAK_CUTS => {
                reason.get_or_insert(short);
                (to, cuts) = (0.9 * to, cuts + 1);
            }
            _ => {
                let lowered = reason.map(|reason| PeakLowered { from: peak, to, reason });
                let mut profile = profile;
                if let Some(l) = &lowered {
                    profile.notes.push(format!(
                        "peak lowered from {:.4} to {:.4} m³/h: at {:.4}, {}",
                        l.from, l.to, l.from, l.reason
                    ));
                }
                return (profile, lowered);
            }
        }
    }
}

/// Each agent's peak demand on `profile` (m³/h; 0 for a pump or a valve without a column).
fn peak_design_flows(agents: &agents::Agents, profile: &DemandProfile) -> Vec<f64> {
    let max = profile.max_per_valve();
    agents.list.iter().map(|a| profile.valves.iter().position(|v| *v == a.id).map_or(0.0, |j| max[j])).collect()
}

/// The KY4 diurnal curve at hour `h` (periodic, smooth): a Catmull-Rom spline through the hourly
/// factors placed at the middle of each hour.
pub fn ky4_factor(h: f64) -> f64 {
    let f = &KY4_HOURLY_FACTORS;
    let x = (h - 0.5).rem_euclid(24.0);
    let i = x.floor() as usize;
    let u = x - i as f64;
    let p = |k: isize| f[(i as isize + k).rem_euclid(24) as usize];
    let (p0, p1, p2, p3) = (p(-1), p(0), p(1), p(2));
    0.5 * (2.0 * p1
        + (p2 - p0) * u
        + (2.0 * p0 - 5.0 * p1 + 4.0 * p2 - p3) * u * u
        + (3.0 * p1 - p0 - 3.0 * p2 + p3) * u * u * u)
}

/// The 30-minute day profile: the KY4 curve compressed (1 h → 75 s), scaled so that an average
/// zone peaks near `peak`, with a seeded scale and time shift per zone and short AR(1)
/// fluctuations, clipped to [0, max_demand].
pub fn day_profile(p: &DayProfileParams) -> DemandProfile {
    let mut rng = ChaCha8Rng::seed_from_u64(p.seed);
    let peak_factor = (0..2400).map(|k| ky4_factor(k as f64 / 100.0)).fold(0.0, f64::max);
    let zones: Vec<(f64, f64)> = p
        .valves
        .iter()
        .map(|_| {
            let scale = 1.0 + p.zone_spread * (2.0 * rng.random::<f64>() - 1.0);
            let shift = p.zone_shift_hours * (2.0 * rng.random::<f64>() - 1.0);
            (scale, shift)
        })
        .collect();
    let n = (24.0 * p.seconds_per_hour / p.step).round() as usize;
    let a = (-p.step / p.noise_correlation).exp();
    let innovation = p.noise_std * (1.0 - a * a).sqrt();
    let mut noise = vec![0.0; p.valves.len()];
    let rows = (0..n)
        .map(|k| {
            let hour = k as f64 * p.step / p.seconds_per_hour;
            zones
                .iter()
                .zip(noise.iter_mut())
                .map(|(&(scale, shift), e)| {
                    *e = a * *e + innovation * standard_normal(&mut rng);
                    let base = p.peak * scale * ky4_factor(hour - shift) / peak_factor;
                    (base + *e).clamp(0.0, p.max_demand)
                })
                .collect()
        })
        .collect();
    let notes = vec![
        "fluidmas demand profile: 24-hour residential demand compressed to 30 minutes (1 h -> 75 s)".to_string(),
        "source: hourly demand factors of the KY4 network (University of Kentucky benchmark set, as shipped with WNTR)"
            .to_string(),
        format!(
            "generator: day_profile seconds_per_hour={} step={} peak={} zone_spread={} zone_shift_hours={} noise_std={} noise_correlation={} max_demand={} seed={}",
            p.seconds_per_hour,
            p.step,
            p.peak,
            p.zone_spread,
            p.zone_shift_hours,
            p.noise_std,
            p.noise_correlation,
            p.max_demand,
            p.seed
        ),
        "units: time s, demand m3/h; each row holds until the next".to_string(),
    ];
    DemandProfile { step: p.step, valves: p.valves.clone(), rows, notes }
}

/// The 30-second start-up profile: valves 1, 3, 5 start demanding `demand` at 1, 11 and 21 s
/// and keep demanding to the end; valves 2 and 4 demand nothing ([`staggered_startup`] of the
/// booster station's five valves).
pub fn startup_profile(demand: f64) -> DemandProfile {
    let valves: Vec<String> = (1..=5).map(|k| format!("valve{k}")).collect();
    let mut profile = staggered_startup(&valves, demand);
    profile.notes = vec![
        "fluidmas demand profile: 30-second start-up (paper Fig. 3c-ii)".to_string(),
        format!("generator: startup_profile demand={demand}: valves 1, 3, 5 start at 1, 11, 21 s"),
        "units: time s, demand m3/h; each row holds until the next".to_string(),
    ];
    profile
}

/// The start-up of the paper's Fig. 8 for any list of consumer valves: every other valve (the
/// 1st, 3rd, 5th, … of `valves`) starts demanding `demand` (m³/h) and keeps demanding to the
/// end of the 30 s; the k-th of the n started valves starts at t_k = 1 + 20 k / (n − 1) s (1 s
/// for n = 1), so the first starts at 1 s and the last at 21 s; the others demand nothing.
pub fn staggered_startup(valves: &[String], demand: f64) -> DemandProfile {
    let started = valves.len().div_ceil(2);
    let start = |j: usize| {
        j.is_multiple_of(2).then(|| {
            let k = (j / 2) as f64;
            if started > 1 { 1.0 + 20.0 * k / (started - 1) as f64 } else { 1.0 }
        })
    };
    let starts: Vec<Option<f64>> = (0..valves.len()).map(start).collect();
    let step = 0.5;
    let rows = (0..60)
        .map(|k| {
            let t = k as f64 * step;
            starts.iter().map(|s| if s.is_some_and(|s| t >= s) { demand } else { 0.0 }).collect()
        })
        .collect();
    let notes = vec![
        format!(
            "fluidmas demand profile: 30-second start-up of every other consumer, {started} of them from 1 s to 21 s"
        ),
        format!("generator: staggered_startup demand={demand}"),
        "units: time s, demand m3/h; each row holds until the next".to_string(),
    ];
    DemandProfile { step, valves: valves.to_vec(), rows, notes }
}

/// A training profile for MADRL: `episodes` episodes of `episode` seconds, each valve's demand
/// drawn from U(0, max_demand) and held for `hold` seconds.
pub fn training_profile(
    valves: &[String],
    episodes: usize,
    episode: f64,
    hold: f64,
    max_demand: f64,
    seed: u64,
) -> DemandProfile {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let n = (episodes as f64 * episode / hold).round() as usize;
    let rows = learning::env::training_demands(valves.len(), n, max_demand, &mut rng);
    let notes = vec![format!(
        "generator: training_profile episodes={episodes} episode={episode} hold={hold} max_demand={max_demand} seed={seed}"
    )];
    DemandProfile { step: hold, valves: valves.to_vec(), rows, notes }
}

/// A standard normal sample by Box–Muller from two uniforms.
fn standard_normal(rng: &mut ChaCha8Rng) -> f64 {
    let u1: f64 = 1.0 - rng.random::<f64>(); // (0, 1]
    let u2: f64 = rng.random();
    (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_spline_passes_through_the_hourly_factors() {
        for (h, f) in KY4_HOURLY_FACTORS.iter().enumerate() {
            assert!((ky4_factor(h as f64 + 0.5) - f).abs() < 1e-12);
        }
    }

    #[test]
    fn day_profile_is_seeded_bounded_and_peaks_near_the_target() {
        let p = day_profile(&DayProfileParams::default());
        assert_eq!(p.rows.len(), 3600);
        assert_eq!(p, day_profile(&DayProfileParams::default()), "same seed, same numbers");
        assert_ne!(p, day_profile(&DayProfileParams { seed: 7, ..DayProfileParams::default() }));
        assert!(p.rows.iter().flatten().all(|&q| (0.0..=0.8).contains(&q)));
        let peaks = p.max_per_valve();
        let mean_peak = peaks.iter().sum::<f64>() / peaks.len() as f64;
        assert!((0.5..0.8).contains(&mean_peak), "{peaks:?}");
        // night demand is far below the evening peak
        let night: f64 = p.at(3.0 * 75.0).iter().sum();
        let evening: f64 = p.at(20.0 * 75.0).iter().sum();
        assert!(evening > 3.0 * night, "{night} vs {evening}");
    }

    #[test]
    fn the_day_profile_of_a_generated_building_has_a_column_per_valve_within_bounds() {
        let spec = hydraulics::generate::BuildingSpec::new(3, 4, 1);
        let net = hydraulics::generate::building(&spec).unwrap();
        let peak = scaled_peak(spec.consumers_per_pump());
        assert!((peak - 0.25).abs() < 1e-12, "3 m³/h over 12 consumers: {peak}");
        let params = DayProfileParams::for_network(&net, peak, 9);
        let p = day_profile(&params);
        let ids: Vec<String> = net.valves().map(|(k, _)| net.links[k].id.clone()).collect();
        assert_eq!(p.valves, ids);
        assert_eq!(p.valves[0], "zone1.valve1");
        assert_eq!(p.rows.len(), 3600);
        assert!(p.rows.iter().flatten().all(|q| q.is_finite() && (0.0..=params.max_demand).contains(q)));
        assert!((params.max_demand - 0.8 * 0.25 / 0.6).abs() < 1e-12);
        let peaks = p.max_per_valve();
        let mean_peak = peaks.iter().sum::<f64>() / peaks.len() as f64;
        assert!((0.8 * peak..1.34 * peak).contains(&mean_peak), "{peaks:?}");
        assert_eq!(p, day_profile(&DayProfileParams::for_network(&net, peak, 9)), "same seed, same numbers");
        assert_ne!(p, day_profile(&DayProfileParams::for_network(&net, peak, 10)));
        // The booster station's valves at the default peak: the default profile itself.
        let booster = DayProfileParams::for_network(&hydraulics::booster_station(), 0.6, 2024);
        assert_eq!(booster, DayProfileParams::default());
    }

    #[test]
    fn csv_round_trip_and_hold() {
        let p = startup_profile(0.5);
        let q = DemandProfile::parse_csv(&p.to_csv(), Path::new("p.csv")).unwrap();
        assert_eq!(p, q);
        assert_eq!(q.at(0.99)[0], 0.0);
        assert_eq!(q.at(1.0)[0], 0.5);
        assert_eq!(q.at(10.9)[2], 0.0);
        assert_eq!(q.at(11.2)[2], 0.5);
        assert_eq!(q.at(100.0)[4], 0.5, "holds the last row");
        assert!((q.duration() - 30.0).abs() < 1e-12);
    }

    #[test]
    fn bad_csv_names_the_line() {
        let e = DemandProfile::parse_csv("time_s,valve1\n0,0.1\n0.5,-2\n", Path::new("p.csv")).unwrap_err();
        assert!(e.to_string().contains("p.csv, line 3") && e.to_string().contains("valve1"), "{e}");
        let e = DemandProfile::parse_csv("time_s,valve1\n0,0.1\n0.7,0.1\n1.0,0.1\n", Path::new("p.csv")).unwrap_err();
        assert!(e.to_string().contains("uniform"), "{e}");
    }

    fn parse_error(text: &str) -> String {
        DemandProfile::parse_csv(text, Path::new("p.csv")).unwrap_err().to_string()
    }

    #[test]
    fn demands_beyond_the_bound_or_not_finite_are_refused_with_file_line_column_and_value() {
        let e = parse_error("# note\ntime_s,valve1,valve2\n0,0.1,0.2\n0.5,0.1,1e300\n");
        assert!(e.starts_with("p.csv, line 4: column 'valve2'") && e.contains("got 1e300"), "{e}");
        for bad in ["inf", "-inf", "NaN", "1000000.1", "-0.1"] {
            let e = parse_error(&format!("time_s,valve1\n0,0.1\n0.5,{bad}\n"));
            assert!(e.starts_with("p.csv, line 3: column 'valve1'") && e.ends_with(&format!("got {bad}")), "{e}");
        }
        let at_bound = DemandProfile::parse_csv("time_s,valve1\n0,0\n0.5,1e6\n", Path::new("p.csv")).unwrap();
        assert_eq!(at_bound.rows, vec![vec![0.0], vec![MAX_DEMAND_M3H]]);
        let e = parse_error("time_s,valve1\n0,0.1\ninf,0.1\n");
        assert!(e.starts_with("p.csv, line 3: column 'time_s'") && e.ends_with("got inf"), "{e}");
    }

    #[test]
    fn a_valve_named_twice_or_a_nameless_column_is_refused() {
        let e = parse_error("# a\n# b\ntime_s,valve1,valve2,valve1\n0,0.1,0.2,0.3\n0.5,0.1,0.2,0.3\n");
        assert!(e.starts_with("p.csv, line 3: column 'valve1' appears twice"), "{e}");
        let e = parse_error("time_s,valve1,\"valve1\"\n0,0.1,0.3\n0.5,0.1,0.3\n");
        assert!(e.contains("column 'valve1' appears twice"), "{e}");
        let e = parse_error("time_s,valve1,,valve2\n0,0.1,0.2,0.3\n0.5,0.1,0.2,0.3\n");
        assert!(e.starts_with("p.csv, line 1: column 3: the header names no valve"), "{e}");
    }

    #[test]
    fn ids_with_commas_quotes_and_hashes_round_trip() {
        let mut p = startup_profile(0.5);
        p.valves = vec!["valve \"1\", upper".into(), "v,2".into(), "#3".into(), "v4".into(), "valve5".into()];
        let text = p.to_csv();
        assert!(text.contains("time_s,\"valve \"\"1\"\", upper\",\"v,2\",\"#3\",v4,valve5\n"), "{text}");
        assert_eq!(DemandProfile::parse_csv(&text, Path::new("p.csv")).unwrap(), p);
    }

    #[test]
    fn lines_are_counted_over_comments_blank_lines_and_crlf() {
        let text = "# source\r\n\r\ntime_s,valve1\r\n# between\r\n0,0.1\r\n\r\n0.5,x\r\n";
        let e = parse_error(text);
        assert!(e.starts_with("p.csv, line 7: column 'valve1': 'x' is not a number"), "{e}");
        let ok = DemandProfile::parse_csv(&text.replace('x', "0.2"), Path::new("p.csv")).unwrap();
        assert_eq!(ok.notes, ["source", "between"]);
        assert_eq!(ok.rows, vec![vec![0.1], vec![0.2]]);
        let e = parse_error("time_s,valve1\n0,0.1\n0.5\n");
        assert!(e.starts_with("p.csv, line 3: expected 2 values, found 1"), "{e}");
        let e = parse_error("time_s,valve1\n0,0.1\n0.5,0.1\n1.1,0.1\n");
        assert!(e.starts_with("p.csv, line 4: column 'time_s': times must step uniformly"), "{e}");
    }

    #[test]
    fn training_profile_holds_each_draw_for_half_a_second() {
        let v = vec!["valve1".to_string(), "valve2".to_string()];
        let p = training_profile(&v, 3, 4.0, 0.5, 0.8, 1);
        assert_eq!(p.rows.len(), 24);
        assert!((p.duration() - 12.0).abs() < 1e-12);
        assert_eq!(p, training_profile(&v, 3, 4.0, 0.5, 0.8, 1));
    }

    /// A building whose reference pumps fall short at the scaled peak (50 zones × 9 consumers)
    /// gets a lower one, by 10 % steps, at which constant pressure's design has every pump set
    /// serving its valves below full speed, and its profile says so; one that serves at the
    /// scaled peak (3 × 4, 200 × 4) keeps the profile of [`plant_day_profile`].
    #[test]
    fn a_generated_plants_peak_is_lowered_only_where_its_pumps_fall_short() {
        use hydraulics::generate::{BuildingSpec, building};
        for spec in [BuildingSpec::new(3, 4, 1), BuildingSpec::new(200, 4, 1)] {
            let net = building(&spec).unwrap();
            let (profile, lowered) = servable_plant_day_profile(&net, spec.consumers_per_pump(), 9);
            assert_eq!((profile, lowered), (plant_day_profile(&net, spec.consumers_per_pump(), 9), None));
        }
        let spec = BuildingSpec::new(50, 9, 1);
        let net = building(&spec).unwrap();
        let (profile, lowered) = servable_plant_day_profile(&net, spec.consumers_per_pump(), 9);
        let l = lowered.expect("lowered");
        assert!((l.from - 3.0 / 450.0).abs() < 1e-12 && l.reason.contains("zone1.pump"), "{l:?}");
        let cuts = (l.to / l.from).ln() / 0.9f64.ln();
        assert!((cuts - cuts.round()).abs() < 1e-9 && (1.0..=3.0).contains(&cuts.round()), "{l:?}");
        assert!(profile.notes.iter().any(|n| n.starts_with("peak lowered from 0.0067")), "{:?}", profile.notes);
        let agents = agents::Agents::from_network(&net, &agents::CostWeights::default());
        let flows = peak_design_flows(&agents, &profile);
        let designs = control::design::design_pressure_curves(&net, &agents, &flows, false).unwrap();
        assert!(designs.iter().all(|(_, d)| d.feasible && d.speed < 1.0), "{designs:?}");
    }
}

#[cfg(test)]
mod shipped {
    use super::*;

    fn shipped(name: &str) -> String {
        std::fs::read_to_string(format!("{}/../../data/profiles/{name}", env!("CARGO_MANIFEST_DIR"))).unwrap()
    }

    /// The shipped profiles are exactly what the generators make, so the data never silently
    /// changes: regenerate with `fluidmas profile day --seed 2024 --out data/profiles/day30min.csv`.
    #[test]
    fn shipped_profiles_match_their_generators() {
        assert_eq!(shipped("day30min.csv"), day_profile(&DayProfileParams::default()).to_csv());
        assert_eq!(shipped("startup30s.csv"), startup_profile(0.5).to_csv());
    }
}
