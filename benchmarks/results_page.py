"""The results page: every measured figure in ``benchmarks/results``, as tables, on one page.

    python benchmarks/results_page.py            # writes benchmarks/results/README.md
    python benchmarks/results_page.py --check    # exits 1 if that page is not current

Nothing on the page is typed by hand: each section is made from the files a benchmark
wrote (its JSON, or the markdown tables it wrote from that JSON), in the order of
:data:`SECTIONS`; a result file that no section names is listed at the end with its
figures, so a new benchmark shows up without an edit here. The test suite runs
``--check``, so the page cannot fall behind the files.
"""
from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
RESULTS = ROOT / "benchmarks" / "results"
PAGE = RESULTS / "README.md"
sys.path.insert(0, str(ROOT))

SECTIONS = (
    ("Per-frame model against the keypoint rig", "per_frame_small",
     "python benchmarks/per_frame_quality.py"),
    ("Per-frame model on the keypoint rig (train --rig), three seeds", "per_frame_rig_small",
     "python benchmarks/per_frame_quality.py evaluate|rank --checkpoint RIG0 RIG1 RIG2"),
    ("Per-frame model on the keypoint rig with bone-heat weights, three seeds",
     "per_frame_rig_heat_small",
     "python benchmarks/per_frame_quality.py evaluate --checkpoint HEAT0 HEAT1 HEAT2"),
    ("Per-frame model on the keypoint rig with the volume loss, three seeds",
     "per_frame_rig_volume_small",
     "python benchmarks/per_frame_quality.py evaluate|rank --checkpoint VOL0 VOL1 VOL2"),
    ("Per-frame model on the rig, screened solve and volume loss, three seeds",
     "per_frame_rig_screen_small",
     "python benchmarks/per_frame_quality.py evaluate|rank --checkpoint SCR0 SCR1 SCR2"),
    ("The default model (smf_small_rig.pt): the rig, bone heat, screened solve, three seeds",
     "per_frame_rig_heat_screen_small",
     "python benchmarks/per_frame_quality.py evaluate|rank --checkpoint HEAT0 HEAT1 HEAT2"),
    ("Per-frame model on the keypoint rig: stretch, volume and area recipes, one seed each",
     "rig_variants_small",
     "python benchmarks/rig_variants.py --checkpoint NAME=CKPT ..."),
    ("Per-frame model on the rig, screened solve: the dataset and notebook 06's characters",
     "rig_variants_screen_small",
     "python benchmarks/rig_variants.py --checkpoint NAME=CKPT ..."),
    ("Per-frame model on the rig, screened solve, bone-heat against distance weights",
     "rig_variants_heat_screen_small",
     "python benchmarks/rig_variants.py --checkpoint NAME=CKPT ..."),
    ("Baselines without learning (small)", "baselines_small",
     "python benchmarks/baselines.py --preset small"),
    ("Baselines without learning (tiny)", "baselines_tiny",
     "python benchmarks/baselines.py --preset tiny"),
    ("Ablations, three seeds", "ablations_small",
     "python benchmarks/ablation_table.py --out benchmarks/results/ablations_small"),
    ("The kinetic codes on 2D keypoints, three seeds", "codes_2d_small",
     "python -m smf_lite train --keypoint-dim 2 [--no-kinetic-codes]; benchmarks/compare_runs.py"),
    ("The temporal correction, three seeds", "correction_seeds_small",
     "python benchmarks/correction_seeds.py"),
    ("Where the per-frame error is: regions and bone swing", "where_errors_small",
     "python benchmarks/where_errors_are.py --checkpoint NAME=CKPT ... --preset small"),
    ("What a correction could take off (the dynamic part's ceiling)",
     "dynamic_ceiling_small", "python benchmarks/dynamic_ceiling.py"),
    ("Where the temporal correction acts: soft vertices, fast frames", "dynamic_part_small",
     "python benchmarks/dynamic_part.py"),
    ("Kinetic codes and per-frame deformation", "kinetic_and_deformation_small.json",
     "python benchmarks/kinetic_and_deformation.py"),
    ("2D keypoints: training views", "views_2d_small",
     "training runs, then python benchmarks/compare_runs.py (its README below)"),
    ("2D keypoints: the stretch loss", "stretch_2d_small",
     "training runs, then python benchmarks/compare_runs.py (its README below)"),
    ("2D keypoints lifted by geometry, animated by the 3D model", "lifting_small",
     "python benchmarks/lifting.py evaluate"),
    ("2D keypoints lifted by geometry, animated by the default model on the rig",
     "lifting_rig_small",
     ("python benchmarks/lifting.py evaluate --checkpoint-3d smf_lite/assets/smf_small_rig.pt "
      "--out benchmarks/results/lifting_rig_small")),
    ("Turned inputs", "turned_inputs_small.json", "python benchmarks/turned_inputs.py"),
    ("Noisy keypoints and the input smoother", "noisy_input_small",
     "python benchmarks/noisy_input.py --draws 1"),
    ("Video to keypoints", "video_tiny.json", "python benchmarks/video.py"),
    ("Soft-tissue dynamics of the data", "dynamics_tiny.json", "python benchmarks/dynamics.py"),
    ("Speed of the full model, one thread", "inference_small.json",
     ("python benchmarks/inference.py --checkpoint smf_lite/assets/smf_small_full.pt "
     "--frames 128 --repeats 3 --threads 1 --json benchmarks/results/inference_small.json")),
    ("Speed of the full model, two threads", "inference_small_2_threads.json",
     ("python benchmarks/inference.py --checkpoint smf_lite/assets/smf_small_full.pt "
     "--frames 128 --repeats 3 --threads 2 --json "
     "benchmarks/results/inference_small_2_threads.json")),
    ("A character at an artist's size", "large_mesh.json", "python benchmarks/large_mesh.py"),
    ("The Poisson solve", "poisson_sphere.json",
     ("python benchmarks/poisson.py --mesh sphere --repeats 30 --json "
     "benchmarks/results/poisson_sphere.json")),
)
"""(title, file or folder under benchmarks/results, the command that writes it)."""

MAX_ROWS = 60  # a flattened JSON longer than this is cut (the file has the rest)


def _number(v) -> str:
    if isinstance(v, bool) or v is None:
        return str(v)
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        if not math.isfinite(v):
            return "n/a"
        return f"{v:.4g}"
    return str(v)


def _flat(d, prefix: str = "") -> list[tuple[str, str]]:
    """(dotted key, value) of every number, string or short list in a JSON object; long
    strings (profiles, tables) and per-sequence lists are left to the file."""
    rows = []
    for k, v in d.items():
        key = f"{prefix}{k}"
        if isinstance(v, dict):
            rows += _flat(v, key + ".")
        elif isinstance(v, list):
            if len(v) <= 6 and all(not isinstance(x, (dict, list)) for x in v):
                rows.append((key, ", ".join(_number(x) for x in v)))
        elif isinstance(v, str):
            if "\n" not in v and len(v) <= 160:
                rows.append((key, v))
        else:
            rows.append((key, _number(v)))
    return rows


def json_section(path: Path) -> str:
    """A result file as markdown: the tables it carries, an evaluation's tables, or its
    figures as a key | value table."""
    data = json.loads(path.read_text(encoding="utf-8"))
    parts = []
    if isinstance(data, dict) and data.get("schema", "").startswith("smf_lite.evaluation"):
        from smf_lite.evaluation.results import markdown_table, quality_table

        parts.append(markdown_table(data))
        if data.get("quality_metrics"):
            parts.append(quality_table(data))
        return "\n\n".join(parts)
    if isinstance(data, dict):
        for key in ("methods_markdown", "markdown"):
            if isinstance(data.get(key), str):
                parts.append(data[key].strip())
        if parts:
            return "\n\n".join(parts)
        rows = _flat(data)
        cut = len(rows) > MAX_ROWS
        lines = ["| figure | value |", "|---|---|"]
        lines += [f"| {k} | {v} |" for k, v in rows[:MAX_ROWS]]
        if cut:
            lines.append(f"| ... | {len(rows) - MAX_ROWS} more in the file |")
        return "\n".join(lines)
    return f"(a JSON {type(data).__name__}; see the file)"


def folder_section(folder: Path) -> str:
    """A result folder: the markdown tables its benchmark wrote (sorted by name), else
    each JSON file's section; figures (PNG) are linked."""
    mds = sorted(p for p in folder.glob("*.md") if p.name != "README.md")
    readme = folder / "README.md"
    parts = []
    if readme.is_file():
        parts.append(readme.read_text(encoding="utf-8").strip())
    for md in mds:
        parts.append(f"`{md.relative_to(RESULTS)}`:\n\n" + md.read_text(encoding="utf-8").strip())
    rows = folder / "rows.json"  # how each row of the folder's tables was trained
    if rows.is_file():
        recipes = json.loads(rows.read_text(encoding="utf-8"))
        parts.append(f"`{rows.relative_to(RESULTS)}`, each row's recipe:\n\n| row | recipe |\n|---|---|\n"
                     + "\n".join(f"| {k} | {v} |" for k, v in recipes.items()))
    if not parts:
        for js in sorted(folder.rglob("*.json")):
            parts.append(f"`{js.relative_to(RESULTS)}`:\n\n" + json_section(js))
    for png in sorted(folder.glob("*.png")):
        parts.append(f"![{png.stem}]({png.relative_to(RESULTS)})")
    return "\n\n".join(parts)


def build_page() -> str:
    out = ["# Results", "",
           ("Every figure below is read from the files in this folder, which the named "
           "command wrote; `python benchmarks/results_page.py` makes this page from them "
           "(do not edit it by hand). L2-V, L2-dV and Shape are in cm, L2-N in degrees."), ""]
    named = set()
    for title, name, command in SECTIONS:
        path = RESULTS / name
        named.add(name)
        if not path.exists():
            continue
        if path.is_dir():
            body = folder_section(path)
        elif path.with_suffix(".md").is_file():  # the tables its benchmark wrote from it
            named.add(path.with_suffix(".md").name)
            body = path.with_suffix(".md").read_text(encoding="utf-8").strip()
        else:
            body = json_section(path)
        out += [f"## {title}", "", f"From `{command}` (`benchmarks/results/{name}`).", "",
                body, ""]
    rest = sorted(p for p in RESULTS.iterdir()
                  if p.name not in named and p.name != "README.md" and not p.name.startswith("."))
    if rest:
        out += ["## Other results", ""]
        for p in rest:
            body = folder_section(p) if p.is_dir() else (
                json_section(p) if p.suffix == ".json" else
                p.read_text(encoding="utf-8").strip() if p.suffix == ".md" else "")
            out += [f"### `{p.name}`", "", body, ""]
    return "\n".join(out).rstrip() + "\n"


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--check", action="store_true",
                   help="exit 1 (and say so) if the page differs from what the files give")
    args = p.parse_args(argv)
    page = build_page()
    if args.check:
        current = PAGE.read_text(encoding="utf-8") if PAGE.is_file() else ""
        if current != page:
            print(f"{PAGE.relative_to(ROOT)} is not current: run "
                  f"`python benchmarks/results_page.py`")
            return 1
        print(f"{PAGE.relative_to(ROOT)} is current")
        return 0
    from smf_lite.io import atomic_write_text

    atomic_write_text(PAGE, page)
    print(f"wrote {PAGE.relative_to(ROOT)} ({len(page.splitlines())} lines)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
