//! `fluidmas sweep scale` on tiny plants: the staged folder with scale.csv, scale.json and the
//! figures, a row per plant and controller, bad options refused before anything is written.

use std::process::Command;

fn fluidmas(args: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_fluidmas")).args(args).output().expect("runs")
}

#[test]
fn sweep_scale_on_two_tiny_plants_writes_a_row_per_plant_and_controller() {
    let root = std::env::temp_dir().join(format!("fluidmas-cli-scale-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&root);
    let out = root.join("scale");
    let dir = out.to_str().unwrap();
    let args = [
        "sweep",
        "scale",
        "--sizes",
        "1x2,2x2",
        "--controllers",
        "constant-pressure,market,optimal,madrl-central",
        "--duration",
        "5",
        "--out",
        dir,
    ];
    let run = fluidmas(&args);
    assert!(run.status.success(), "{}", String::from_utf8_lossy(&run.stderr));
    let table = String::from_utf8_lossy(&run.stdout);
    assert_eq!(table.lines().count(), 1 + 2 * 4, "{table}");
    assert!(table.lines().any(|l| l.starts_with("2x2") && l.contains("madrl-central") && l.contains("not_applicable")));
    let csv = std::fs::read_to_string(out.join("scale.csv")).unwrap();
    let rows: Vec<&str> = csv.lines().skip(1).collect();
    assert_eq!(rows.len(), 8, "{csv}");
    for plant in ["1x2", "2x2"] {
        let market = rows.iter().find(|r| r.starts_with(&format!("{plant},")) && r.contains(",market,ran,")).unwrap();
        // messages_per_step is the 13th column.
        let messages: f64 = market.split(',').nth(12).unwrap().parse().unwrap();
        assert!(messages > 0.0, "{market}");
    }
    for f in [
        "scale.json",
        "scale_time.svg",
        "scale_time.png",
        "scale_time_p99.svg",
        "scale_messages.svg",
        "scale_messages.png",
    ] {
        assert!(out.join(f).is_file(), "{f}");
    }
    // A non-empty folder is refused; a bad size or controller before anything is written.
    let again = fluidmas(&args);
    assert!(!again.status.success() && String::from_utf8_lossy(&again.stderr).contains("--force"));
    let other = root.join("other");
    let bad = fluidmas(&["sweep", "scale", "--sizes", "3y2", "--out", other.to_str().unwrap()]);
    assert!(String::from_utf8_lossy(&bad.stderr).contains("plant '3y2'"), "{}", String::from_utf8_lossy(&bad.stderr));
    let bad = fluidmas(&["sweep", "scale", "--controllers", "pid", "--out", other.to_str().unwrap()]);
    assert!(String::from_utf8_lossy(&bad.stderr).contains("unknown controller 'pid'"));
    assert!(!other.exists());
    std::fs::remove_dir_all(&root).unwrap();
}
