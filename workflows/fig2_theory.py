"""Scene Fig. 2 (theory): the EFT panels (Fig. 2A, 2B, S3 and the full-spectrum comparison,
`fig2ab_eft.py`) and the holographic panel (Fig. 2C, S4–S6, `fig2c_holography.py`) in one run,
with a report embedding both.

    python workflows/fig2_theory.py                  # small presets, a minute or two
    python workflows/fig2_theory.py --preset full --out runs/fig2_full
"""
from __future__ import annotations

import argparse
import pathlib
import sys

HERE = pathlib.Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--preset", choices=("small", "full"), default="small",
                    help="small (default) or full grids for both scenes")
    ap.add_argument("--out", default="runs/fig2_theory")
    args = ap.parse_args(argv)
    import fig2ab_eft
    import fig2c_holography

    out = pathlib.Path(args.out)
    fig2ab_eft.main(["--preset", args.preset, "--out", str(out / "eft")])
    fig2c_holography.main(["--preset", args.preset, "--out",
                           str(out / "holography")])
    pngs_e = sorted((out / "eft").glob("*.png"))
    pngs_h = sorted((out / "holography").glob("*.png"))
    lines = ["# Fig. 2 — theory", ""]
    for title, d, pngs in (("EFT (SM S1–S2)", "eft", pngs_e), ("Holography (SM S3–S6)", "holography", pngs_h)):
        lines += [f"## {title}", ""] + [f"![{p.stem}]({d}/{p.name})" for p in pngs] + [""]
    (out / "report.md").write_text("\n".join(lines))
    print(f"report: {out / 'report.md'}")
    return 0


if __name__ == "__main__":
    from granshear.workflow import run_scene

    sys.exit(run_scene(main))
