"""Build the report: execute the planned notebooks with papermill into data/executed/, then render _site/."""
from __future__ import annotations

import argparse
import dataclasses
import hashlib
import json
import os
import shlex
import signal
import subprocess
import sys
import threading
import time
import traceback
from dataclasses import dataclass
from datetime import datetime, timezone
from pathlib import Path
from typing import Any

from analysis.core.display import duration_text
from analysis.core.notebook_params import NotebookParameterError, check_values
from analysis.core.provenance import EXECUTED_NOTEBOOK_ENV, code_version, load_sidecars, page_stem
from analysis.site.build_inputs import BuildInputs, needed_requirements, page_input_values, resolve_build_inputs
from analysis.site.landing import landing_markdown, placeholder_markdown
from analysis.site.offline import SitePage, render_offline
from analysis.site.plan import (
    Grid,
    PageSpec,
    PageStatus,
    ReportPlan,
    Requirement,
    load_navbar,
    load_plan,
    nav_documents,
    nav_sections,
    nav_titles,
)
from analysis.site.quarto import Renderer, choose_renderer, quarto_version, render_quarto, stage_quarto_project
from runners.atomic_io import atomic_write_json, sha256_bytes, sha256_file
from runners.config import (
    ENV_VARS,
    EXECUTED_DIR,
    FIGURES_DIR,
    PROJECT_ROOT,
    SITE_DIR,
)

DEFAULT_PLAN = PROJECT_ROOT / "notebooks" / "report_plan.yml"
DEFAULT_QUARTO = PROJECT_ROOT / "_quarto.yml"
DEFAULT_INDEX = PROJECT_ROOT / "index.qmd"
STAGE_DIR = PROJECT_ROOT / "_build" / "site"
BUILD_RECORD = "build.json"
KEY_SUFFIX = ".key.json"
# Kernels inherit the environment: an inherited MPLBACKEND=Agg would hide every inline figure.
KERNEL_ENV = {"MPLBACKEND": "module://matplotlib_inline.backend_inline"}
# Kernels talk to the build over Unix sockets (IPC), not TCP on localhost: nothing is reachable from the network,
# and ipykernel has no reason to print its "Kernel is running over TCP without encryption" warning per page.
KERNEL_TRANSPORT = "ipc"
# jupyter_client interrupts (SIGINT) every kernel it shuts down, and ipykernel logs that as an ERROR
# ("KeyboardInterrupt caught in kernel") after a page that ended fine; a cell's real error reaches the page and the
# build's line through the notebook, not through the kernel's log.
KERNEL_ARGUMENTS = ("--IPKernelApp.log_level=CRITICAL",)
INJECTABLE = (Requirement.ARCHIVE, Requirement.KITTI_POSES, Requirement.SEQUENCES)


@dataclass(frozen=True)
class BuildOptions:
    """Everything one build needs; tests point the folders at a temporary directory."""

    plan: Path = DEFAULT_PLAN
    quarto_config: Path = DEFAULT_QUARTO
    index: Path = DEFAULT_INDEX
    executed_dir: Path = EXECUTED_DIR
    figures_dir: Path = FIGURES_DIR
    site_dir: Path = SITE_DIR
    stage_dir: Path = STAGE_DIR
    renderer: Renderer = Renderer.AUTO
    only: tuple[str, ...] = ()
    archive: str | None = None
    kitti_poses: str | None = None
    sequences: str | None = None
    force: bool = False
    render_only: bool = False  # execute nothing; render the earlier executed copies
    execution_timeout_s: int | None = None
    grid: Grid = Grid.DEFAULT  # the plan's reduced default grids, or its full: overrides
    corruption_samples: str | None = None
    offline: bool = False  # never fetch (also $FOD_OFFLINE=1): pages whose inputs are not here are skipped
    screens: bool = True  # after rendering: the reader view in Chromium, one screenshot per page (main only)


def available_inputs(options: BuildOptions) -> dict[Requirement, str | None]:
    """Location of each requirement, or None when it is not available here (local copies and cache; no fetch)."""
    return resolve_build_inputs(dataclasses.replace(options, offline=True), set())[1].locations


def input_environment(options: BuildOptions) -> dict[str, str]:
    """Input locations given on the command line, as the environment variables runners.config reads.

    Kernels inherit them, so notebooks that take no location parameter still use the build's inputs.
    """
    given = {"archive": options.archive, "kitti_poses": options.kitti_poses, "sequences": options.sequences,
             "corruption_samples": options.corruption_samples}
    return {ENV_VARS[key]: str(Path(value).expanduser().resolve()) for key, value in given.items() if value}


def _source_fingerprint() -> str:
    digest = hashlib.sha256()
    for package in ("analysis", "runners"):
        for path in sorted((PROJECT_ROOT / package).rglob("*.py")):
            digest.update(str(path.relative_to(PROJECT_ROOT)).encode() + b"\0" + path.read_bytes())
    return digest.hexdigest()


def execution_key(notebook: Path, parameters: dict[str, Any], environment: dict[str, str] | None = None) -> str:
    """Changes whenever the notebook, its parameters, the input locations or the project's Python sources change."""
    payload = json.dumps({"notebook": sha256_bytes(notebook.read_bytes()), "parameters": parameters,
                          "environment": environment or {}, "sources": _source_fingerprint()},
                         sort_keys=True, default=str)
    return sha256_bytes(payload.encode())


def page_parameters(page: PageSpec, notebook: Path, inputs: dict[Requirement, str | None] | BuildInputs,
                    grid: Grid = Grid.DEFAULT) -> dict[str, Any]:
    """Plan parameters (of ``grid``) plus build-level input locations the notebook declares and the plan does not set."""
    import papermill
    declared = papermill.inspect_notebook(str(notebook))
    parameters = page.parameters_for(grid)
    values = page_input_values(inputs) if isinstance(inputs, BuildInputs) else \
        {r.value: inputs[r] for r in INJECTABLE if inputs.get(r)}
    for name, where in values.items():
        if name in declared and name not in parameters:
            parameters[name] = where
    return parameters


def _error_summary(error: BaseException) -> str:
    ename, evalue = getattr(error, "ename", type(error).__name__), getattr(error, "evalue", str(error))
    cell = getattr(error, "exec_count", None)
    where = f" in cell {cell}" if cell is not None else ""
    return f"{ename}{where}: {str(evalue)[:500]}"


def kernel_manager_config() -> Any:
    """traitlets config of the kernel manager papermill starts for each page (the transport, see above)."""
    from traitlets.config import Config

    return Config({"KernelManager": {"transport": KERNEL_TRANSPORT}})


def execute_page(page: PageSpec, notebook: Path, parameters: dict[str, Any], options: BuildOptions) -> dict[str, Any]:
    """Execute one notebook with papermill (atomically into executed_dir); never raises for notebook errors."""
    import papermill
    target = options.executed_dir / page.notebook
    key_file = options.executed_dir / f"{page.stem}{KEY_SUFFIX}"
    key = execution_key(notebook, parameters, input_environment(options))
    if not options.force and target.is_file() and key_file.is_file():
        previous = json.loads(key_file.read_text(encoding="utf-8"))
        if previous.get("key") == key and previous.get("status") == PageStatus.OK.value:
            problem = artifact_problem(previous.get("artifacts") or {}, options.figures_dir)
            if problem is None:
                return {"status": PageStatus.CACHED.value, "reason": "up to date, not re-executed",
                        "executed": str(target), "duration_s": None}
    target.parent.mkdir(parents=True, exist_ok=True)
    partial = target.with_name(f".{target.stem}.running.ipynb")
    kernel_env = {**KERNEL_ENV, **input_environment(options), EXECUTED_NOTEBOOK_ENV: str(target)}
    previous_env = {name: os.environ.get(name) for name in kernel_env}
    os.environ.update(kernel_env)
    started = time.monotonic()
    started_at = datetime.now(timezone.utc).replace(microsecond=0)
    record: dict[str, Any] = {"executed": str(target)}
    try:
        papermill.execute_notebook(str(notebook), str(partial), parameters=parameters, kernel_name="python3",
                                   cwd=str(notebook.parent), progress_bar=False, log_output=False,
                                   stderr_file=sys.stderr,  # the pages' progress bars, live (runners.progress)
                                   execution_timeout=options.execution_timeout_s, config=kernel_manager_config(),
                                   extra_arguments=list(KERNEL_ARGUMENTS))
        record.update(status=PageStatus.OK.value, reason="")
    except Exception as error:  # noqa: BLE001 - report every failure, keep building the other pages
        record.update(status=PageStatus.FAILED.value, reason=_error_summary(error))
        if not partial.is_file():
            record["executed"] = None
            record["traceback"] = traceback.format_exc()[-4000:]
    finally:
        for name, value in previous_env.items():
            if value is None:
                os.environ.pop(name, None)
            else:
                os.environ[name] = value
    record["duration_s"] = round(time.monotonic() - started, 2)
    if partial.is_file():
        os.replace(partial, target)
    atomic_write_json(key_file, {"key": key, "status": record["status"], "reason": record["reason"],
                                 "parameters": parameters, "duration_s": record["duration_s"],
                                 "artifacts": page_artifacts(page.stem, options.figures_dir, started_at)})
    return record


def page_artifacts(stem: str, figures_dir: Path, since: datetime) -> dict[str, dict[str, Any]]:
    """What a page's run left in ``figures_dir``: per artifact id, its sidecar's parameters and output hashes."""
    if not figures_dir.is_dir():
        return {}
    kept = {}
    for artifact_id, sidecar in load_sidecars(figures_dir).items():
        created = datetime.fromisoformat(str(sidecar.get("created", "1970-01-01T00:00:00+00:00")))
        if page_stem(sidecar) == stem and created >= since:
            kept[artifact_id] = {"parameters": sidecar.get("parameters"),
                                 "outputs": {fmt: o.get("sha256") for fmt, o in (sidecar.get("outputs") or {}).items()}}
    return kept


def artifact_problem(artifacts: dict[str, dict[str, Any]], figures_dir: Path) -> str | None:
    """Why a cached page's figures and tables are no longer what its run wrote (None: all intact).

    A direct papermill run, an edit or a deletion can change ``figures/`` behind the build's back; the cache
    keeps a page only when each artifact's sidecar still has the recorded parameters and every output file
    still has the recorded sha256.
    """
    for artifact_id, expected in artifacts.items():
        path = figures_dir / f"{artifact_id}.json"
        try:
            sidecar = json.loads(path.read_text(encoding="utf-8"))
        except (OSError, json.JSONDecodeError):
            return f"{path.name} missing or unreadable"
        if sidecar.get("parameters") != expected.get("parameters"):
            return f"{path.name}: parameters changed since this page ran"
        for fmt, sha in (expected.get("outputs") or {}).items():
            output = figures_dir / f"{artifact_id}.{fmt}"
            if (sidecar.get("outputs") or {}).get(fmt, {}).get("sha256") != sha or not output.is_file() \
                    or sha256_file(output) != sha:
                return f"{output.name} changed since this page ran"
    return None


def shared_artifacts(plan: ReportPlan, executed_dir: Path) -> dict[str, list[str]]:
    """Artifact ids that more than one page's last run recorded, with those pages.

    Two pages writing one figure or table id overwrite each other's file, so the cache check of the earlier page
    fails on every build and it re-executes for ever; the build names such ids instead of hiding the cost.
    """
    writers: dict[str, list[str]] = {}
    for page in plan.pages:
        try:
            key = json.loads((executed_dir / f"{page.stem}{KEY_SUFFIX}").read_text(encoding="utf-8"))
        except (OSError, json.JSONDecodeError):
            continue
        for artifact_id in key.get("artifacts") or {}:
            writers.setdefault(artifact_id, []).append(page.stem)
    return {artifact_id: pages for artifact_id, pages in writers.items() if len(pages) > 1}


LEDGER_TABLE = "tbl-ledger.csv"


def ledger_findings(figures_dir: Path) -> str | None:
    """The landing page's findings, computed from the claims ledger the ledger page saved (None if absent)."""
    path = figures_dir / LEDGER_TABLE
    if not path.is_file():
        return None
    import pandas as pd

    from analysis.archive.ledger import findings_markdown
    return findings_markdown(pd.read_csv(path, keep_default_na=False))


def _missing_reason(requirement: str) -> str:
    how = f"set {ENV_VARS[requirement]}"
    if requirement != Requirement.SHARED.value:
        how = f"pass --{requirement.replace('_', '-')} PATH or {how}"
    return f"{requirement} not available ({how})"


def _earlier_run(options: BuildOptions, page: PageSpec) -> str:
    """What an unselected page shows: its earlier executed copy and how that run ended, if known."""
    if not (options.executed_dir / page.notebook).is_file():
        return "not selected; never executed here"
    key_file = options.executed_dir / f"{page.stem}{KEY_SUFFIX}"
    try:
        earlier = json.loads(key_file.read_text(encoding="utf-8"))
    except (OSError, json.JSONDecodeError):
        return "not selected; showing the earlier executed copy"
    ended = earlier.get("status", "?") + (f": {earlier['reason']}" if earlier.get("reason") else "")
    return f"not selected; showing the earlier executed copy (that run: {ended})"


def run_plan(plan: ReportPlan, options: BuildOptions, titles: dict[str, str], sections: dict[str, str],
             build_inputs: BuildInputs | None = None) -> list[dict[str, Any]]:
    """Execute (or skip, with the reason) every plan entry; one record per entry, in plan order."""
    if build_inputs is None:
        options, build_inputs = resolve_build_inputs(dataclasses.replace(options, offline=True), set())
    inputs = build_inputs.locations
    problems = {r.value: why for r, why in build_inputs.problems.items()}
    records: list[dict[str, Any]] = []
    for number, page in enumerate(plan.pages, start=1):
        page_started = time.monotonic()
        notebook = plan.notebook_path(page)
        record: dict[str, Any] = {"notebook": page.notebook, "stem": page.stem, "title": titles.get(page.stem, page.stem),
                                  "section": sections.get(page.stem, ""), "parameters": page.parameters_for(options.grid),
                                  "executed": None, "duration_s": None, "reason": ""}
        missing = [r.value for r in page.requires if not inputs[r]]
        earlier = options.executed_dir / page.notebook
        if not notebook.is_file():
            record.update(status=PageStatus.NOT_PRESENT.value, reason=f"{notebook.name} not present in {plan.notebooks_dir}")
        elif not is_selected(page, options):
            reason = _earlier_run(options, page)
            if not page.runs_in(options.grid):
                reason = f"{_other_grid(page)}; {reason}"
            record.update(status=PageStatus.NOT_SELECTED.value, reason=reason,
                          executed=str(earlier) if earlier.is_file() else None)
        elif missing:
            record.update(status=PageStatus.SKIPPED.value, reason="; ".join(f"{m} not available: {problems[m]}" if m in problems
                                                              else _missing_reason(m) for m in missing))
        else:
            parameters = page_parameters(page, notebook, build_inputs, options.grid)
            record["parameters"] = parameters
            try:
                check_values(notebook, parameters)  # the notebook's own check, before a kernel starts
            except NotebookParameterError as error:
                record.update(status=PageStatus.FAILED.value, reason=str(error))
                records.append(record)
                continue
            record.update(execute_page(page, notebook, parameters, options))
        records.append(record)
        print(page_line(number, len(plan.pages), record, time.monotonic() - page_started), flush=True)
    return records


_duration = duration_text  # one definition (analysis.core.display)


def page_line(number: int, total: int, record: dict[str, Any], seconds: float) -> str:
    """The line printed when a page is done: position, name, status, time (and why, if it did not run)."""
    why = record.get("reason") if record["status"] in (PageStatus.FAILED.value, PageStatus.SKIPPED.value,
                                                       PageStatus.NOT_PRESENT.value) else ""
    line = f"[{number:>{len(str(total))}}/{total}] {record['stem']:<24} {record['status']:<12} {_duration(seconds):>12}"
    return f"{line}  {why[:160]}" if why else line


def closing_lines(record: dict[str, Any], site_dir: Path, elapsed_s: float) -> list[str]:
    """The build's last lines: what happened to the pages, where the site is and how to open it."""
    counts: dict[str, int] = {}
    for page in record["pages"]:
        counts[page["status"]] = counts.get(page["status"], 0) + 1
    summary = ", ".join(f"{n} {status}" for status, n in counts.items())
    index = site_dir / "index.html"
    return [f"{len(record['pages'])} pages ({summary}) in {_duration(elapsed_s)}; "
            f"rendered with {record['renderer_label']}; {record.get('grid', Grid.DEFAULT.value)} grid",
            f"Site: {index}",
            f"Open it:  xdg-open {shlex.quote(str(index))}",
            f"or serve it:  python -m http.server -d {shlex.quote(str(site_dir))}  (then http://localhost:8000)"]


def site_pages(plan: ReportPlan, records: list[dict[str, Any]]) -> list[SitePage]:
    """One SitePage per record: the executed notebook, or a placeholder saying why there is none."""
    return [SitePage(stem=r["stem"], title=r["title"], source_dir=plan.notebooks_dir,
                     executed_notebook=Path(r["executed"]) if r.get("executed") else None,
                     markdown=None if r.get("executed") else placeholder_markdown(r["title"], r)) for r in records]


def is_selected(page: PageSpec, options: BuildOptions) -> bool:
    """Whether this build executes ``page`` (no --render-only; its grids include this build's; --only names it,
    or no --only)."""
    return not options.render_only and page.runs_in(options.grid) and (
        not options.only or page.stem in options.only or page.notebook in options.only)


def _other_grid(page: PageSpec) -> str:
    """Why a page of another grid is not executed, and how to run it."""
    flags = " or ".join(f"--grid {g.value}" for g in page.grids)
    return f"runs only with {flags}"


def selected_pages(plan: ReportPlan, options: BuildOptions) -> list[PageSpec]:
    """The pages this build executes (present and selected): the inputs it fetches are theirs."""
    return [p for p in plan.pages if plan.notebook_path(p).is_file() and is_selected(p, options)]


def document_files(navbar: Any, root: Path) -> dict[str, Path]:
    """Navbar href -> file of every Markdown document the navbar names (Quarto renders them itself)."""
    return {str(path.relative_to(root)): path for _, _, path in nav_documents(navbar, root)}


def document_pages(navbar: Any, root: Path) -> list[SitePage]:
    """The navbar's Markdown documents (docs/*.md) as site pages; one that does not exist says so."""
    pages = []
    for stem, title, path in nav_documents(navbar, root):
        text = path.read_text(encoding="utf-8") if path.is_file() else f"# {title}\n\n`{path.name}` does not exist.\n"
        pages.append(SitePage(stem=stem, title=title, markdown=text))
    return pages


def _command_line(argv: list[str] | None) -> str:
    return "python -m analysis.report_build " + " ".join(shlex.quote(a) for a in (argv or []))


def build(options: BuildOptions, argv: list[str] | None = None) -> dict[str, Any]:
    """Execute and render; return the build record (also written to the site and executed folders)."""
    plan = load_plan(options.plan)
    site_title, navbar = load_navbar(options.quarto_config)
    unknown = set(options.only) - {p.stem for p in plan.pages} - {p.notebook for p in plan.pages}
    if unknown:
        raise SystemExit(f"--only {sorted(unknown)}: not in the report plan {plan.path}")
    started = datetime.now(timezone.utc).isoformat(timespec="seconds")
    options, build_inputs = resolve_build_inputs(options, needed_requirements(selected_pages(plan, options)))
    records = run_plan(plan, options, nav_titles(navbar), nav_sections(navbar), build_inputs)
    renderer = choose_renderer(options.renderer)
    renderer_label = (f"Quarto {quarto_version()}" if renderer is Renderer.QUARTO
                      else "offline renderer (nbconvert HTML, no Quarto on PATH)")
    record: dict[str, Any] = {"started": started, "finished": datetime.now(timezone.utc).isoformat(timespec="seconds"),
                              "renderer": renderer.value, "renderer_label": renderer_label, "pages": records,
                              "grid": Grid(options.grid).value,
                              "code_version": code_version(), "command": _command_line(argv),
                              "plan": str(plan.path), "render_problems": [],
                              **build_inputs.record(),
                              "shared_artifacts": shared_artifacts(plan, options.executed_dir)}
    sidecars = load_sidecars(options.figures_dir) if options.figures_dir.is_dir() else {}
    intro = options.index.read_text(encoding="utf-8") if options.index.is_file() else "---\ntitle: Report\n---\n"
    findings = ledger_findings(options.figures_dir)
    title, markdown, qmd = landing_markdown(intro, records, sidecars, record, findings)
    pages = site_pages(plan, records)
    documents = document_pages(navbar, options.quarto_config.parent)
    if renderer is Renderer.QUARTO:
        stage = stage_quarto_project(options.stage_dir, options.quarto_config, pages, qmd, options.figures_dir,
                                     footer=f"Rendered by {renderer_label} · [build record (JSON)](build.json)",
                                     documents=document_files(navbar, options.quarto_config.parent))
        atomic_write_json(stage / BUILD_RECORD, record)
        try:
            render_quarto(stage, options.site_dir)
        except (RuntimeError, OSError, subprocess.TimeoutExpired) as error:
            if Renderer(options.renderer) is not Renderer.AUTO:
                raise
            # auto: a broken Quarto install must not cost the whole site; say so on the pages and in the record
            renderer = Renderer.OFFLINE
            renderer_label = "offline renderer (nbconvert HTML; Quarto on PATH failed, see build.json)"
            record.update(renderer=renderer.value, renderer_label=renderer_label, quarto_error=str(error)[-4000:])
            title, markdown, qmd = landing_markdown(intro, records, sidecars, record, findings)
    if renderer is Renderer.OFFLINE:
        record["render_problems"] = render_offline(
            options.site_dir, pages + documents, landing_title=title, landing_markdown=markdown, site_title=site_title,
            navbar=navbar, figures_dir=options.figures_dir, renderer_label=renderer_label)
    atomic_write_json(options.site_dir / BUILD_RECORD, record)
    atomic_write_json(options.executed_dir / BUILD_RECORD, record)
    return record


def parse_args(argv: list[str] | None) -> BuildOptions:
    parser = argparse.ArgumentParser(prog="python -m analysis.report_build", description=__doc__, epilog=(
        "The plan is notebooks/report_plan.yml; the navbar is _quarto.yml's website.navbar. A notebook that fails "
        "to execute is still rendered (with its error) and makes the build exit 1 after everything else is done."))
    parser.add_argument("--only", action="append", default=[], metavar="NAME",
                        help="execute only this notebook (stem or file name; repeatable); others keep earlier copies")
    parser.add_argument("--renderer", choices=[r.value for r in Renderer], default=Renderer.AUTO.value)
    parser.add_argument("--archive", help="authors' archive (tarball or extracted tree)")
    parser.add_argument("--kitti-poses", help="folder with KITTI odometry NN.txt poses")
    parser.add_argument("--sequences", help="folder with image sequences")
    parser.add_argument("--corruption-samples", help="the paper's corruption_samples folder")
    parser.add_argument("--offline", action="store_true",
                        help="never touch the network (also FOD_OFFLINE=1): inputs not found locally are not fetched")
    parser.add_argument("--plan", type=Path, default=DEFAULT_PLAN, help="report plan YAML")
    parser.add_argument("--quarto-config", type=Path, default=DEFAULT_QUARTO)
    parser.add_argument("--index", type=Path, default=DEFAULT_INDEX, help="landing page intro (.qmd)")
    parser.add_argument("--executed-dir", type=Path, default=EXECUTED_DIR)
    parser.add_argument("--figures-dir", type=Path, default=FIGURES_DIR)
    parser.add_argument("--site-dir", type=Path, default=SITE_DIR)
    parser.add_argument("--force", action="store_true", help="re-execute notebooks even when up to date")
    parser.add_argument("--render-only", action="store_true", help="execute nothing; render earlier executed copies")
    parser.add_argument("--execution-timeout", type=int, default=None, help="per-cell timeout in seconds")
    parser.add_argument("--grid", choices=[g.value for g in Grid], default=Grid.DEFAULT.value,
                        help="default: the live pages on the plan's reduced grids (the newcomer's build); "
                             "full: each page's full: overrides from the plan (more seeds, severities, families)")
    parser.add_argument("--no-screens", action="store_true",
                        help="skip the reader view and the screenshots under <site>/screens/ after rendering")
    args = parser.parse_args(argv)
    return BuildOptions(plan=args.plan.resolve(), quarto_config=args.quarto_config.resolve(), index=args.index.resolve(),
                        executed_dir=args.executed_dir.resolve(), figures_dir=args.figures_dir.resolve(),
                        site_dir=args.site_dir.resolve(), renderer=Renderer(args.renderer), only=tuple(args.only),
                        archive=args.archive, kitti_poses=args.kitti_poses, sequences=args.sequences,
                        force=args.force, render_only=args.render_only, execution_timeout_s=args.execution_timeout,
                        grid=Grid(args.grid), offline=args.offline, corruption_samples=args.corruption_samples,
                        screens=not args.no_screens)


def _interrupt_on_sigterm(signum: int, frame: Any) -> None:
    raise KeyboardInterrupt(f"signal {signum}")  # lets papermill shut the running kernel down


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    if threading.current_thread() is threading.main_thread():
        signal.signal(signal.SIGTERM, _interrupt_on_sigterm)
    options = parse_args(argv)
    started = time.monotonic()
    record = build(options, argv)
    for problem in record["render_problems"]:
        print(f"  render problem: {problem}")
    for artifact_id, pages in record["shared_artifacts"].items():
        print(f"  warning: {artifact_id} is written by {', '.join(pages)}: each build re-executes one of them")
    failed = [p["stem"] for p in record["pages"] if p["status"] == PageStatus.FAILED.value]
    broken = bool(failed or record["render_problems"])
    if broken:
        print(f"Build FAILED: notebooks that raised: {failed or 'none'}; render problems: {len(record['render_problems'])}")
    print("\n".join(closing_lines(record, options.site_dir, time.monotonic() - started)))
    if options.screens:
        print(reader_view_line(options.site_dir), flush=True)
    return 1 if broken else 0


def reader_view_line(site_dir: Path) -> str:
    """The closing line: every page's full-page screenshot (and reader-view problems) under <site>/screens/."""
    from analysis.site.browser_check import find_chromium
    from analysis.site.reader_check import SCREENS_DIR, check_reader_view
    screens = site_dir / SCREENS_DIR
    if find_chromium() is None:
        return f"Screens: none (no Chromium on PATH; scripts/setup_env.sh installs it), would be {screens}/"
    try:
        reports = check_reader_view(site_dir)
    except (OSError, RuntimeError, TimeoutError) as error:  # the site is built; a browser failure must not hide it
        return f"Screens: not made ({type(error).__name__}: {error})"
    bad = [r.page for r in reports if r.problems]
    problems = (f"reader view: {len(bad)} page(s) with problems, see python -m analysis.site.reader_check "
                f"{shlex.quote(str(site_dir))}") if bad else "reader view: no problems"
    return f"Screens: {screens}/ (one full-page screenshot per page; {problems})"


if __name__ == "__main__":
    sys.exit(main())
