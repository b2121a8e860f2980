"""The paper's Fig. 7 for the conventional strategies from Python: energy against flow deviation
of constant and proportional pressure over the safety factor S, on the 30-minute day.

    python examples/python/figure.py --out out/fig7          # the whole day, 12 runs
    python examples/python/figure.py --quick --out out/fig7  # the 30-s start-up instead

Each run is `fluidmas.run` (the Rust runner; it releases the GIL, so the runs go in parallel
threads). Writes OUT/fig7.csv and OUT/fig7.svg (drawn here, no plotting library needed) and
prints the table.
"""

import argparse
import concurrent.futures
import os
import pathlib

import fluidmas

ROOT = pathlib.Path(__file__).resolve().parents[2]
STRATEGIES = {"constant-pressure": "#1f77b4", "proportional-pressure": "#ff7f0e"}
SAFETY_FACTORS = [1.0, 1.1, 1.2, 1.3, 1.4, 1.5]


def svg(points: dict[str, list[tuple[float, float, float]]], title: str) -> str:
    """A scatter of (flow deviation, energy) per strategy, each point labelled with its S."""
    w, h, m = 640, 440, 60
    xs = [p[1] for ps in points.values() for p in ps]
    ys = [p[2] for ps in points.values() for p in ps]
    (x0, x1), (y0, y1) = (min(xs), max(xs)), (min(ys), max(ys))
    pad = lambda a, b: ((b - a) * 0.08 or abs(a) * 0.05 or 1.0)
    x0, x1, y0, y1 = x0 - pad(x0, x1), x1 + pad(x0, x1), y0 - pad(y0, y1), y1 + pad(y0, y1)
    sx = lambda x: m + (x - x0) / (x1 - x0) * (w - 2 * m)
    sy = lambda y: h - m - (y - y0) / (y1 - y0) * (h - 2 * m)
    out = [
        f'<svg xmlns="http://www.w3.org/2000/svg" width="{w}" height="{h}" font-family="sans-serif" font-size="12">',
        f'<rect width="{w}" height="{h}" fill="white"/>',
        f'<text x="{w / 2}" y="24" text-anchor="middle" font-size="14">{title}</text>',
        f'<line x1="{m}" y1="{h - m}" x2="{w - m}" y2="{h - m}" stroke="black"/>',
        f'<line x1="{m}" y1="{m}" x2="{m}" y2="{h - m}" stroke="black"/>',
        f'<text x="{w / 2}" y="{h - 18}" text-anchor="middle">mean flow deviation (m³/h)</text>',
        f'<text x="18" y="{h / 2}" text-anchor="middle" transform="rotate(-90 18 {h / 2})">energy (kWh)</text>',
        f'<text x="{m}" y="{h - m + 16}" text-anchor="middle">{x0:.4f}</text>',
        f'<text x="{w - m}" y="{h - m + 16}" text-anchor="middle">{x1:.4f}</text>',
        f'<text x="{m - 6}" y="{h - m}" text-anchor="end">{y0:.4f}</text>',
        f'<text x="{m - 6}" y="{m + 4}" text-anchor="end">{y1:.4f}</text>',
    ]
    for k, (name, ps) in enumerate(points.items()):
        colour = STRATEGIES[name]
        path = " ".join(f"{sx(x):.1f},{sy(y):.1f}" for _, x, y in ps)
        out.append(f'<polyline points="{path}" fill="none" stroke="{colour}"/>')
        for s, x, y in ps:
            out.append(f'<circle cx="{sx(x):.1f}" cy="{sy(y):.1f}" r="4" fill="{colour}"/>')
            out.append(f'<text x="{sx(x) + 6:.1f}" y="{sy(y) - 6:.1f}" fill="{colour}">S={s:g}</text>')
        out.append(f'<text x="{w - m - 150}" y="{m + 16 * k}" fill="{colour}">● {name}</text>')
    out.append("</svg>")
    return "\n".join(out) + "\n"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", default="out/fig7", help="output folder")
    parser.add_argument("--quick", action="store_true", help="the 30-s start-up instead of the day")
    args = parser.parse_args()
    scenario = ROOT / "data" / "scenarios" / ("startup30s.toml" if args.quick else "day30min.toml")
    runs = [(name, s) for name in STRATEGIES for s in SAFETY_FACTORS]
    with concurrent.futures.ThreadPoolExecutor(max_workers=os.cpu_count()) as pool:
        summaries = list(pool.map(lambda r: fluidmas.run(scenario, r[0], {"safety_factor": r[1]})[0], runs))
    points: dict[str, list[tuple[float, float, float]]] = {name: [] for name in STRATEGIES}
    out = pathlib.Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    lines = ["controller,safety_factor,energy_kwh,flow_deviation_mean_m3h,total_cost"]
    print(f"{'controller':24s} {'S':>4s} {'energy kWh':>11s} {'deviation m³/h':>15s} {'total cost':>11s}")
    for (name, s), summary in zip(runs, summaries):
        e, d, c = summary["energy_kwh"], summary["flow_deviation_mean"], summary["total_cost"]
        points[name].append((s, d, e))
        lines.append(f"{name},{s},{e},{d},{c}")
        print(f"{name:24s} {s:4.1f} {e:11.5f} {d:15.5f} {c:11.3f}")
    (out / "fig7.csv").write_text("\n".join(lines) + "\n")
    (out / "fig7.svg").write_text(svg(points, f"Fig. 7: conventional strategies over S ({scenario.stem})"))
    print(f"→ {out / 'fig7.csv'}, {out / 'fig7.svg'}")


if __name__ == "__main__":
    main()
