//! `fluidmas controllers --network NET`: which controllers apply to a plant, and why not.

use std::process::Command;

const NET: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/../../data/networks/booster_station.toml");

fn fluidmas(args: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_fluidmas")).args(args).output().expect("runs")
}

/// The verdict line of controller `name` in the output of `fluidmas controllers --network`.
fn verdict<'a>(stdout: &'a str, name: &str) -> &'a str {
    let section = stdout.split("applies to network").nth(1).expect("an applicability section");
    section
        .lines()
        .find_map(|l| l.trim_start().strip_prefix(name).filter(|rest| rest.starts_with(' ')).map(str::trim))
        .unwrap_or_else(|| panic!("no line for {name} in {section}"))
}

#[test]
fn every_controller_applies_to_the_booster_station() {
    let out = fluidmas(&["controllers", "--network", NET]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(text.contains("applies to network 'booster_station'"), "{text}");
    for name in ["uncontrolled", "constant-pressure", "proportional-pressure", "market"] {
        assert_eq!(verdict(&text, name), "yes", "{name}");
    }
    for name in ["optimal", "mpc", "dmpc"] {
        assert_eq!(verdict(&text, name), "yes (shipped surrogate)", "{name}");
    }
    assert_eq!(verdict(&text, "madrl-central"), "yes");
    assert_eq!(verdict(&text, "madrl-partial"), "yes");
}

#[test]
fn on_a_ring_main_the_market_does_not_apply_and_mpc_trains_a_surrogate_on_first_use() {
    // The booster station with a pipe from j3 back to j1: the lower riser becomes a ring main.
    let toml = std::fs::read_to_string(NET).unwrap().replace("name = \"booster_station\"", "name = \"ring_main\"")
        + "\n[[links]]\nid = \"ring\"\ntype = \"pipe\"\nfrom = \"j3\"\nto = \"j1\"\nresistance = 0.005\n";
    let dir = std::env::temp_dir().join(format!("fluidmas-applicability-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("ring_main.toml");
    std::fs::write(&path, toml).unwrap();
    let out = fluidmas(&["controllers", "--network", path.to_str().unwrap()]);
    let text = String::from_utf8_lossy(&out.stdout).to_string();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let market = verdict(&text, "market");
    assert!(market.starts_with("no:") && market.contains("not fed along a tree"), "{market}");
    for link in ["riser2", "riser3", "ring"] {
        assert!(market.contains(link), "{link} not in: {market}");
    }
    assert_eq!(verdict(&text, "constant-pressure"), "yes");
    assert_eq!(verdict(&text, "optimal"), "yes");
    let mpc = verdict(&text, "mpc");
    assert!(mpc.starts_with("yes (trains a surrogate on first use, about "), "{mpc}");
    assert!(mpc.contains(&dir.join("ring_main.surrogate-").display().to_string()), "{mpc}");
    // The shipped policies were trained on the booster station: same agent ids, another plant.
    let madrl = verdict(&text, "madrl-partial");
    assert!(madrl.starts_with("no:") && madrl.contains("fluidmas train madrl --network NET"), "{madrl}");
    assert!(madrl.contains("fnv1a64:9756d06b35b312a2"), "the booster station's fingerprint: {madrl}");
    // A surrogate file given for the check is loaded and checked: the shipped one is another plant's.
    let shipped = dir.join("booster.json");
    std::fs::copy(concat!(env!("CARGO_MANIFEST_DIR"), "/../../data/surrogate/booster_station.json"), &shipped).unwrap();
    let arg = format!("surrogate={}", shipped.display());
    let out = fluidmas(&["controllers", "--network", path.to_str().unwrap(), "--param", &arg]);
    let text = String::from_utf8_lossy(&out.stdout).to_string();
    let mpc = verdict(&text, "mpc");
    assert!(mpc.contains("booster.json") && mpc.contains("not network 'ring_main'"), "{mpc}");
    let bad = fluidmas(&["controllers", "--network", path.to_str().unwrap(), "--param", "gain=2"]);
    assert!(!bad.status.success() && String::from_utf8_lossy(&bad.stderr).contains("gain"));
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn train_madrl_defaults_to_the_built_in_booster_station() {
    // From a folder without data/networks: the built-in plant, so training starts; an unknown
    // hyperparameter stops it before anything is written.
    let dir = std::env::temp_dir().join(format!("fluidmas-train-default-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let out = Command::new(env!("CARGO_BIN_EXE_fluidmas"))
        .args(["train", "madrl", "--observation", "partial", "--param", "no_such=1", "--out", "o"])
        .current_dir(&dir)
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr).to_string();
    std::fs::remove_dir_all(&dir).ok();
    assert!(!out.status.success());
    assert!(err.contains("no_such") && !err.contains("booster_station.toml"), "{err}");
}
