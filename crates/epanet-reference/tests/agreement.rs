//! fluidmas against EPANET itself on every shipped network: every node head and every link flow,
//! first at t = 0 (the steady snapshot), then at every hydraulic time of the extended period,
//! within issue #18's tolerance (1e-3 relative; floors 1e-3 m, 1e-3 of the largest flow).
//!
//! Each network has two tests, `<name>_t0` and `<name>_period`; each prints its comparison (the
//! worst head and flow with their place and time). They skip with a notice when EPANET's library
//! is absent and fail then when `FLUIDMAS_REQUIRE_EPANET=1`. Where fluidmas is known to disagree
//! the test is `#[ignore]`d with the worst difference as its reason (docs/epanet.md, "Agreement"):
//! `cargo test --release -p epanet-reference --test agreement -- --ignored` runs those.

use std::path::Path;

use epanet_reference::{
    Tolerance, compare, fluidmas_run, fluidmas_snapshot, network, reference_or_skip, shipped_networks,
};

/// What a test compares.
#[derive(Clone, Copy)]
enum Span {
    /// The steady snapshot at t = 0 (fluidmas run with the duration set to 0).
    Start,
    /// Every hydraulic time of the extended period.
    Period,
}

/// Runs both sides on the shipped network `file` and compares them over `span`.
fn agrees(file: &str, span: Span) {
    agrees_on(&network(file), file, span);
}

/// Runs both sides on the network at `path` (called `file`) and compares them over `span`.
fn agrees_on(path: &Path, file: &str, span: Span) {
    let what = match span {
        Span::Start => format!("{file} at t = 0"),
        Span::Period => format!("{file} at every hydraulic time"),
    };
    let Some(epanet) = reference_or_skip(&what) else { return };
    let reference = epanet.run(path).unwrap_or_else(|error| panic!("EPANET on {what}: {error}"));
    assert!(reference.warnings.is_empty(), "EPANET warns on {file}: {:?}", reference.warnings);
    let (reference, fluidmas) = match span {
        Span::Start => (reference.trajectory.first(1), fluidmas_snapshot(path)),
        Span::Period => (reference.trajectory, fluidmas_run(path)),
    };
    let fluidmas = fluidmas.unwrap_or_else(|error| panic!("{what}: {error}"));
    let comparison = compare(&reference, &fluidmas, Tolerance::ISSUE_18);
    println!("{what}: {comparison}");
    assert!(comparison.passed(), "{what}: {comparison}");
}

/// `name_t0, name_period: "file.inp";`, each test name optionally preceded by attributes (an
/// `#[ignore = "why"]` where fluidmas is known to disagree, so that the reason shows in every run
/// and `cargo test -- --ignored` runs it).
macro_rules! agreement {
    ($($(#[$t0_meta:meta])* $t0:ident, $(#[$period_meta:meta])* $period:ident: $file:literal;)*) => {
        $(
            #[test]
            $(#[$t0_meta])*
            fn $t0() {
                agrees($file, Span::Start);
            }

            #[test]
            $(#[$period_meta])*
            fn $period() {
                agrees($file, Span::Period);
            }
        )*

        /// Every shipped network has its pair of tests above.
        #[test]
        fn every_shipped_network_is_compared() {
            let listed = [$($file),*];
            for path in shipped_networks() {
                let name = path.file_name().map(|name| name.to_string_lossy().into_owned()).unwrap_or_default();
                assert!(listed.contains(&name.as_str()), "{name} is shipped but not compared");
            }
        }
    };
}

agreement! {
    net1_t0,
    net1_period: "Net1.inp";
    net2_t0,
    net2_period: "Net2.inp";
    net3_t0,
    net3_period: "Net3.inp";
    tank_fill_drain_t0,
    tank_fill_drain_period: "tank-fill-drain.inp";
    valve_prv_t0,
    valve_prv_period: "valve-prv.inp";
    valve_psv_t0,
    valve_psv_period: "valve-psv.inp";
    valve_pbv_t0,
    valve_pbv_period: "valve-pbv.inp";
    valve_fcv_t0,
    valve_fcv_period: "valve-fcv.inp";
    valve_tcv_t0,
    valve_tcv_period: "valve-tcv.inp";
    valve_gpv_t0, valve_gpv_period: "valve-gpv.inp";
    pda_t0, pda_period: "pda.inp";
    emitters_t0, emitters_period: "emitters.inp";
    headloss_dw_t0, headloss_dw_period: "headloss-dw.inp";
    headloss_cm_t0, headloss_cm_period: "headloss-cm.inp";
    pumps_t0, pumps_period: "pumps.inp";
    controls_t0, controls_period: "controls.inp";
    cv_pipe_t0, cv_pipe_period: "cv-pipe.inp";
    units_cfs_t0, units_cfs_period: "units-cfs.inp";
    units_gpm_t0, units_gpm_period: "units-gpm.inp";
    units_mgd_t0, units_mgd_period: "units-mgd.inp";
    units_imgd_t0, units_imgd_period: "units-imgd.inp";
    units_afd_t0, units_afd_period: "units-afd.inp";
    units_lps_t0, units_lps_period: "units-lps.inp";
    units_lpm_t0, units_lpm_period: "units-lpm.inp";
    units_mld_t0, units_mld_period: "units-mld.inp";
    units_cmh_t0, units_cmh_period: "units-cmh.inp";
    units_cmd_t0, units_cmd_period: "units-cmd.inp";
    units_cms_t0, units_cms_period: "units-cms.inp";
    grid_t0,
    grid_period: "grid-100x100.inp";
}

/// Net3 with its `ACCURACY 0.001` made 1e-9 (a copy in the temporary folder): EPANET's tank 1
/// then reaches 17.1 ft at 76,778 s, not 76,779 s, and fluidmas, stopping at the same accuracy,
/// agrees at every time there too.
#[test]
fn net3_at_accuracy_1e_9_period() {
    let text = std::fs::read_to_string(network("Net3.inp")).unwrap_or_else(|error| panic!("Net3.inp: {error}"));
    let accuracy = |line: &str| line.trim_start().to_ascii_uppercase().starts_with("ACCURACY");
    assert_eq!(text.lines().filter(|line| accuracy(line)).count(), 1, "Net3.inp sets ACCURACY once");
    let tight: Vec<&str> = text.lines().map(|line| if accuracy(line) { " Accuracy 1e-9" } else { line }).collect();
    let path = std::env::temp_dir().join(format!("fluidmas-net3-accuracy-1e-9-{}.inp", std::process::id()));
    std::fs::write(&path, tight.join("\n")).unwrap_or_else(|error| panic!("{}: {error}", path.display()));
    agrees_on(&path, "Net3.inp at ACCURACY 1e-9", Span::Period);
    std::fs::remove_file(&path).unwrap_or_else(|error| panic!("{}: {error}", path.display()));
}
