//! `report.html`: the study for a reader, self-contained (figures embedded as PNG data URIs,
//! the SVG beside them in `figures/`), a view of [`Results`] alone, so that every number on the
//! page is one in `results.json`. Each number's cell carries its exact value in `data-value`
//! (the shortest decimal that reads back to the same `f64`) beside the rounded text.
//!
//! A short script at the end checks, once the page has loaded, that every embedded figure has
//! decoded to a non-zero size and writes the count into `#page-check` (`data-figures-ok`,
//! `data-figures`, `data-tables`), for a reader and for the end-to-end test in headless Chromium.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use base64::Engine as _;

use crate::results::{ControllerRow, MERITS, NOT_APPLICABLE, Results, shown};
use crate::study::CENTRAL;

/// A figure the page embeds could not be read.
#[derive(Debug, thiserror::Error)]
#[error("cannot read the figure {path}: {error}")]
pub struct ReportError {
    pub path: PathBuf,
    pub error: std::io::Error,
}

/// Escape text for HTML.
pub fn escape(s: &str) -> String {
    s.replace('&', "&amp;").replace('<', "&lt;").replace('>', "&gt;").replace('"', "&quot;")
}

/// A table cell for a number: rounded text, exact value in `data-value`; "n/a" for none.
fn cell(field: &str, v: Option<f64>) -> String {
    match v {
        Some(v) if v.is_finite() => {
            format!("<td class=\"num\" data-field=\"{field}\" data-value=\"{v}\">{}</td>", shown(field, v))
        }
        _ => format!("<td class=\"na\" data-field=\"{field}\">n/a</td>"),
    }
}

/// A table cell for a ratio of `field` with `note` after it (the exact ratio in `data-value`);
/// "n/a" for none.
fn relative_cell(field: &str, v: Option<f64>, note: &str) -> String {
    match v {
        Some(v) if v.is_finite() => format!(
            "<td class=\"num\" data-field=\"{field}\" data-value=\"{v}\">{}{}</td>",
            shown("relative", v),
            escape(note)
        ),
        _ => "<td class=\"na\">n/a</td>".into(),
    }
}

/// The cells of a row's figures of merit, in the order of [`MERITS`].
fn row_cells(c: &ControllerRow) -> String {
    MERITS.iter().zip(c.merits()).map(|((field, _), v)| cell(field, v)).collect()
}

/// The headings of [`row_cells`].
fn row_head() -> String {
    MERITS.iter().map(|(_, heading)| format!("<th>{}</th>", escape(heading))).collect()
}

/// The name cell of a row: a link to its run folder, or "not available" with the reason.
fn name_cell(label: &str, c: &ControllerRow) -> String {
    if c.available {
        format!("<td><a href=\"{}/summary.json\">{}</a></td>", escape(&c.run), escape(label))
    } else {
        format!("<td>{} <span class=\"na\">({})</span></td>", escape(label), escape(&c.skip_text()))
    }
}

const STYLE: &str = "body{font-family:sans-serif;max-width:1200px;margin:2em auto;padding:0 1em;color:#222;line-height:1.4}\
table{border-collapse:collapse;margin:1em 0;font-size:0.9em}th,td{border:1px solid #ccc;padding:3px 7px;vertical-align:top}\
th{background:#f3f3f3}td.num{text-align:right;font-variant-numeric:tabular-nums}.na{color:#999}\
figure{margin:1.5em 0;border:1px solid #ddd;padding:0.5em}figure img{max-width:100%;height:auto;display:block}\
figcaption{font-size:0.9em;color:#444}.holds{color:#060;font-weight:bold}.fails{color:#a00;font-weight:bold}\
.untested{color:#777;font-weight:bold}.note{background:#fff8e0;padding:0.5em 1em;border-left:4px solid #e0b000}";

/// Read a figure file from the report folder as a data URI.
fn data_uri(out: &Path, rel: &str) -> Result<String, ReportError> {
    let path = out.join(rel);
    let bytes = std::fs::read(&path).map_err(|error| ReportError { path, error })?;
    Ok(format!("data:image/png;base64,{}", base64::engine::general_purpose::STANDARD.encode(bytes)))
}

/// The page for `r`; its figures are read from `out`.
pub fn html(r: &Results, out: &Path) -> Result<String, ReportError> {
    let mut h = String::new();
    let (title, about) = if r.plant.booster_station {
        (
            "a booster station".to_string(),
            "Our plant is a rig-scale rebuild (DESIGN.md §3), not the paper's Dymola model, so our numbers differ \
             from the paper's; the claims below compare the shapes."
                .to_string(),
        )
    } else {
        let pumps: Vec<&str> = r.plant.pumps.iter().map(|p| p.id.as_str()).collect();
        (
            r.plant.name.clone(),
            format!(
                "The plant is {} ({} pumps: {}; {} valves), not the paper's booster station: the claims below ask \
                 whether the paper's findings hold on it, and those about the booster station's own pumps are not \
                 tested.",
                r.plant.name,
                pumps.len(),
                pumps.join(", "),
                r.plant.valves.len()
            ),
        )
    };
    let _ = write!(
        h,
        "<!DOCTYPE html>\n<html lang=\"en\"><head><meta charset=\"utf-8\"><title>fluidmas — reproduction of the \
         study</title><style>{STYLE}</style></head><body>\n<h1>Distributed control of {} — the study, \
         reproduced</h1>\n<p>Made by <code>fluidmas reproduce</code> ({}) after Logan, Stürmer, Müller and Pelz, \
         <i>Comparing Approaches to Distributed Control of Fluid Systems based on Multi-Agent Systems</i>, section \
         3. Every number here is in <a href=\"results.json\">results.json</a>; each run's files are in its folder \
         below <code>runs/</code>. {}</p>\n",
        escape(&title),
        escape(&r.software_version),
        escape(&about)
    );
    if r.study.quick {
        let _ = writeln!(
            h,
            "<p class=\"note\" id=\"quick-note\">Quick mode: the day runs cover only the first {:.0} s of the \
             30-minute profile, the sweeps are shorter (rounds {:?}, t_fail {:?} min, faults {:?} at {:?} min). \
             Run without <code>--quick</code> for the study.</p>",
            r.study.day_duration_s, r.study.dmpc_rounds, r.study.t_fail_min, r.study.faults, r.study.fault_onsets_min
        );
    }
    // One line per controller that does not apply, with why (its label is its name).
    let not_applicable: Vec<String> = r
        .controllers
        .iter()
        .filter(|(l, c)| c.not_applicable() && **l == c.controller)
        .map(|(l, c)| format!("{l}: {}", c.reason.as_deref().unwrap_or("").trim_start_matches(NOT_APPLICABLE)))
        .collect();
    if !not_applicable.is_empty() {
        let _ = writeln!(
            h,
            "<p class=\"note\" id=\"not-applicable-note\">Not applicable to this plant — {}. Their rows show n/a \
             and the claims that need them are not tested.</p>",
            escape(&not_applicable.join("; "))
        );
    }
    let unavailable: Vec<&str> =
        r.controllers.iter().filter(|(_, c)| !c.available && !c.not_applicable()).map(|(l, _)| l.as_str()).collect();
    if !unavailable.is_empty() {
        let _ = writeln!(
            h,
            "<p class=\"note\" id=\"unavailable-note\">Not available in this build: {}. Their rows show n/a and the \
             claims that need them are not tested; they run here as soon as they are built in.</p>",
            escape(&unavailable.join(", "))
        );
    }
    plant(&mut h, r);
    controllers(&mut h, r);
    figures(&mut h, r, out)?;
    startup(&mut h, r);
    sweeps(&mut h, r);
    disruption(&mut h, r);
    faults(&mut h, r);
    if let Some(scale) = &r.scale {
        h += &scale.html_section(&escape, &|rel| data_uri(out, rel))?;
    }
    claims(&mut h, r);
    runs(&mut h, r);
    h += "<p id=\"page-check\">Page check: the script did not run.</p>\n<script>\nwindow.addEventListener('load', \
          function () {\n  var imgs = document.querySelectorAll('img.plot');\n  var ok = 0;\n  imgs.forEach(function \
          (i) { var b = i.getBoundingClientRect(); if (i.complete && i.naturalWidth > 0 && b.width > 0 && b.height > \
          0) ok++; });\n  var p = document.getElementById('page-check');\n  p.dataset.figuresOk = ok;\n  \
          p.dataset.figures = imgs.length;\n  p.dataset.tables = document.querySelectorAll('table').length;\n  \
          p.textContent = 'Page check: ' + ok + ' of ' + imgs.length + ' figures rendered, ' + p.dataset.tables + ' \
          tables.';\n});\n</script>\n</body></html>\n";
    Ok(h)
}

fn plant(h: &mut String, r: &Results) {
    let p = &r.plant;
    let _ = write!(
        h,
        "<section id=\"plant\"><h2>The plant and its parameters</h2><p>Network <code>{}</code> ({}). Pumps: head \
         Δp = α1 Q² + α2 Q n + α3 n² (bar, Q in m³/h), power P = β1 Q³ + β2 Q² n + β3 Q n² + β4 n³ + β5 (W). \
         Valves: Δp = Q|Q| / (Kvs v)².</p>\n<table id=\"pumps-table\"><tr><th>pump</th><th>z (m)</th><th>α1 (bar/(m³/h)²), \
         α2 (bar/(m³/h)), α3 (bar)</th><th>β1 … β5 (W)</th><th>n_min</th><th>n_max</th><th>P_min (W)</th><th>P_max (W)</th></tr>\n",
        escape(&p.name),
        escape(&p.file)
    );
    let join = |v: &[f64]| v.iter().map(|x| format!("{x:.6}")).collect::<Vec<_>>().join(", ");
    for u in &p.pumps {
        let _ = writeln!(
            h,
            "<tr><td>{}</td><td>{}</td><td>{}</td><td>{}</td><td>{}</td><td>{}</td><td>{}</td><td>{}</td></tr>",
            escape(&u.id),
            u.elevation_m,
            join(&u.alpha),
            join(&u.beta),
            u.speed_min,
            u.speed_max,
            u.power_min_w,
            u.power_max_w
        );
    }
    h.push_str(
        "</table>\n<table id=\"valves-table\"><tr><th>valve</th><th>z (m)</th><th>Kvs (m³/h at 1 bar)</th></tr>\n",
    );
    for v in &p.valves {
        let _ = writeln!(h, "<tr><td>{}</td><td>{}</td><td>{}</td></tr>", escape(&v.id), v.elevation_m, v.kvs);
    }
    h.push_str("</table>\n<table id=\"pipes-table\"><tr><th>pipe</th><th>from → to</th><th>l (bar/(m³/h)^m)</th><th>m</th><th>check valve</th></tr>\n");
    for q in &p.pipes {
        let _ = writeln!(
            h,
            "<tr><td>{}</td><td>{} → {}</td><td>{}</td><td>{}</td><td>{}</td></tr>",
            escape(&q.id),
            escape(&q.from),
            escape(&q.to),
            q.resistance,
            q.exponent,
            if q.check_valve { "yes" } else { "no" }
        );
    }
    h.push_str("</table>\n<table id=\"scenarios-table\"><tr><th>scenario</th><th>what</th><th>simulated (s)</th><th>dt (s)</th><th>control period (s)</th><th>seed</th><th>λ_pump</th><th>λ_valve</th></tr>\n");
    for s in &r.scenarios {
        let _ = writeln!(
            h,
            "<tr><td>{}</td><td>{}</td><td>{}</td><td>{}</td><td>{}</td><td>{}</td><td>{}</td><td>{}</td></tr>",
            escape(&s.name),
            escape(&s.description),
            s.duration_s,
            s.dt_s,
            s.control_period_s,
            s.seed,
            s.weight_pump,
            s.weight_valve
        );
    }
    h.push_str("</table><p>Costs per agent and 0.5-s sample: pump λ_pump ((P − P_min)/P_max)², valve λ_valve (Q_demand − Q)²; the total cost is their sum over agents and samples.</p></section>\n");
}

fn controllers(h: &mut String, r: &Results) {
    let _ = write!(
        h,
        "<section id=\"controllers\"><h2>Every controller on the day profile</h2><p>Compute time is the \
         controller's wall-clock time per control step on this machine (runs in parallel, so it varies between \
         runs). Central controllers ({}) run behind a central unit and count its messages.</p>\n<table \
         id=\"controllers-table\"><tr><th>controller</th>{}</tr>\n",
        CENTRAL.join(", "),
        row_head()
    );
    for label in &r.controller_order {
        let Some(c) = r.controllers.get(label) else { continue };
        let _ = writeln!(h, "<tr data-controller=\"{}\">{}{}</tr>", escape(label), name_cell(label, c), row_cells(c));
    }
    h.push_str("</table></section>\n");
}

fn figures(h: &mut String, r: &Results, out: &Path) -> Result<(), ReportError> {
    h.push_str("<section id=\"figures\"><h2>Figures</h2>\n");
    for f in &r.figures {
        let _ = write!(
            h,
            "<figure id=\"fig-{}\"><h3>{} ({} in the paper)</h3>",
            escape(&f.id),
            escape(&f.title),
            escape(&f.paper)
        );
        match (&f.png, &f.svg) {
            (Some(png), Some(svg)) => {
                let _ = write!(
                    h,
                    "<img class=\"plot\" alt=\"{}\" src=\"{}\"><figcaption>{} <a href=\"{}\">SVG</a></figcaption>",
                    escape(&f.title),
                    data_uri(out, png)?,
                    escape(&f.caption),
                    escape(svg)
                );
            }
            _ => {
                let _ = write!(
                    h,
                    "<p class=\"na unavailable\">Not drawn: {}</p>",
                    escape(f.reason.as_deref().unwrap_or("not available"))
                );
            }
        }
        h.push_str("</figure>\n");
    }
    h.push_str("</section>\n");
    Ok(())
}

fn startup(h: &mut String, r: &Results) {
    h.push_str(
        "<section id=\"startup\"><h2>The 30-second start-up</h2><table id=\"startup-table\"><tr><th>controller</th>",
    );
    h.push_str(&row_head());
    h.push_str("<th>settling time per valve (s)</th><th>pumps running before needed</th></tr>\n");
    for (name, s) in &r.startup {
        let (settle, pumps) = (s.settling_texts(), s.pump_texts());
        let _ = writeln!(
            h,
            "<tr data-controller=\"{}\">{}{}<td>{}</td><td>{}</td></tr>",
            escape(name),
            name_cell(name, &s.row),
            row_cells(&s.row),
            escape(&settle.join(", ")),
            escape(&pumps.join("; "))
        );
    }
    h.push_str("</table></section>\n");
}

fn sweeps(h: &mut String, r: &Results) {
    h.push_str("<section id=\"sweeps\"><h2>Communication and bidding rounds</h2>\n");
    for (id, title, points) in [
        ("dmpc-rounds-table", "DMPC, communication rounds", &r.dmpc_rounds),
        ("bidding-rounds-table", "Market, bidding rounds", &r.bidding_rounds),
    ] {
        let _ = writeln!(h, "<h3>{title}</h3><table id=\"{id}\"><tr><th>rounds</th>{}</tr>", row_head());
        for p in points {
            let _ = writeln!(
                h,
                "<tr data-rounds=\"{}\">{}{}</tr>",
                p.rounds,
                name_cell(&p.rounds.to_string(), &p.row),
                row_cells(&p.row)
            );
        }
        h.push_str("</table>\n");
    }
    h.push_str("</section>\n");
}

fn disruption(h: &mut String, r: &Results) {
    let reference = r.normalisation.reference.as_deref().unwrap_or("none");
    let _ = write!(
        h,
        "<section id=\"disruption\"><h2>Communication disruption</h2><p>Partition into {} from t_fail on. Each \
         cell: total cost over the undisrupted cost of <b>{}</b> (the same controller's undisrupted cost in \
         brackets: ÷ own).</p><table id=\"disruption-table\"><tr><th>controller</th><th>undisrupted</th>",
        escape(&r.disruption.groups.iter().map(|g| format!("[{}]", g.join(", "))).collect::<Vec<_>>().join(" | ")),
        escape(reference)
    );
    for t in &r.study.t_fail_min {
        let _ = write!(h, "<th>{t} min</th>");
    }
    h.push_str("</tr>\n");
    for (name, s) in &r.disruption.controllers {
        h.push_str(&sweep_row_start(name, &s.undisrupted));
        for p in &s.points {
            let own = p.relative_to_undisrupted.map_or(String::new(), |v| format!(" ({} own)", shown("relative", v)));
            h.push_str(&relative_cell("relative_to_reference", p.relative_to_reference, &own));
        }
        h.push_str("</tr>\n");
    }
    h.push_str("</table></section>\n");
}

/// A sweep table's row up to its cells: `<tr>`, the controller, its reference run's total cost.
fn sweep_row_start(name: &str, reference: &ControllerRow) -> String {
    format!(
        "<tr data-controller=\"{}\">{}{}",
        escape(name),
        name_cell(name, reference),
        cell("total_cost", reference.total_cost)
    )
}

fn faults(h: &mut String, r: &Results) {
    let targets: Vec<String> = r.fault_targets().into_iter().map(|(f, t)| format!("{f} → {t}")).collect();
    let _ = write!(
        h,
        "<section id=\"faults\"><h2>Technical faults</h2><p>Each fault from its onset to the end of the day \
         (<code>fluidmas sweep faults</code>'s faults, striking: {}). Each cell: total cost over the same \
         controller's undisturbed run, then the unmet demand beyond the undisturbed run's (m³) and the recovery \
         time (s; — where it does not recover).</p><table id=\"faults-table\"><tr><th>controller</th><th>undisturbed</th>",
        escape(&targets.join(", "))
    );
    for f in &r.study.faults {
        for t in &r.study.fault_onsets_min {
            let _ = write!(h, "<th>{} at {t} min</th>", escape(f));
        }
    }
    h.push_str("</tr>\n");
    for (name, s) in &r.faults {
        h.push_str(&sweep_row_start(name, &s.undisturbed));
        for p in &s.points {
            h.push_str(&relative_cell("relative_to_undisturbed", p.relative_to_undisturbed, &p.note()));
        }
        h.push_str("</tr>\n");
    }
    h.push_str("</table></section>\n");
}

fn claims(h: &mut String, r: &Results) {
    let count = |v: Option<bool>| r.claims.iter().filter(|c| c.holds == v).count();
    let _ = writeln!(
        h,
        "<section id=\"claims\"><h2>Paper claim → our result</h2><p>{} hold, {} do not hold, {} not tested.</p>\
         <table id=\"claims-table\"><tr><th>paper claim</th><th>where</th><th>our result</th><th>evidence</th></tr>",
        count(Some(true)),
        count(Some(false)),
        count(None)
    );
    for c in &r.claims {
        let (class, word, value) = match c.holds {
            Some(true) => ("holds", "holds", "true"),
            Some(false) => ("fails", "does not hold", "false"),
            None => ("untested", "not tested", "null"),
        };
        let _ = writeln!(
            h,
            "<tr data-claim=\"{}\" data-holds=\"{value}\"><td>{}</td><td>{}</td><td class=\"{class}\">{word}</td><td>{}</td></tr>",
            escape(&c.id),
            escape(&c.claim),
            escape(&c.paper),
            escape(&c.evidence)
        );
    }
    h.push_str("</table></section>\n");
}

fn runs(h: &mut String, r: &Results) {
    h.push_str("<section id=\"runs\"><h2>Runs</h2><table id=\"runs-table\"><tr><th>folder</th><th>controller</th><th>parameters</th><th>t_fail (min)</th><th>fault</th><th>seed</th><th>wall time (s)</th></tr>\n");
    for run in &r.runs {
        let params: Vec<String> = run.parameters.iter().map(|(k, v)| format!("{k}={v}")).collect();
        let folder = if run.available {
            format!("<a href=\"{0}/summary.json\">{0}</a>", escape(&run.folder))
        } else {
            let skipped = match &run.reason {
                Some(why) if why.starts_with(NOT_APPLICABLE) => "not applicable",
                _ => "not available",
            };
            format!("{} <span class=\"na\">({skipped})</span>", escape(&run.folder))
        };
        let _ = writeln!(
            h,
            "<tr><td>{folder}</td><td>{}</td><td>{}</td><td>{}</td><td>{}</td><td>{}</td><td>{}</td></tr>",
            escape(&run.controller),
            escape(&params.join(", ")),
            run.t_fail_min.map_or("—".into(), |t| t.to_string()),
            run.fault.as_ref().map_or("—".into(), |f| escape(&format!("{} at {} min", f.fault, f.onset_min))),
            run.seed,
            run.wall_s.map_or("—".into(), |w| format!("{w:.2}"))
        );
    }
    h.push_str("</table></section>\n");
}
