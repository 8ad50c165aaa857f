"""The documentation: every command it names exists, every recipe has a page, no link is broken."""

from __future__ import annotations

import functools
import json
import os
import re
import shutil
import subprocess
import sys
from pathlib import Path
from typing import Any

import pytest
import typer
from typer.testing import CliRunner

import droneoffline
from droneoffline.cli import build_app
from droneoffline.data.suite import read_checksums
from droneoffline.data.suite.recipes import load_recipes

ROOT = Path(__file__).resolve().parents[2]
# The docs generators live under docs/_scripts/ (not a package). Put on the path here, not in
# a conftest.py: a second conftest module would hide tests/conftest.py from the other tests.
sys.path.insert(0, str(ROOT / "docs" / "_scripts"))
DOCS = ROOT / "docs"
README = ROOT / "README.md"
README_LIMIT = 12_000

CODE = re.compile(r"```.*?```|`[^`\n]+`", re.S)
#: ``droneoffline`` where a command line starts: a line, a code span, after a path or a shell prompt
MENTION = re.compile(
    r"(?:^[ \t]*|(?<=[`(/])|(?<=\$ )|(?<=&& )|(?<=; )|(?<=do ))droneoffline((?:[ \t]+[a-z][a-z0-9_+-]*)*)",
    re.M,
)
LINK = re.compile(r"!?\[[^\]]*\]\(([^)\s]+)(?:\s+\"[^\"]*\")?\)")


@functools.cache
def generated() -> dict[str, str]:
    import site_pages  # noqa: PLC0415  (docs/_scripts, put on the path above)

    return {p: t for p, t in site_pages.generate("none").items() if isinstance(t, str)}


def hand_written() -> dict[str, str]:
    skip = ("_scripts", "_snippets", ".cache")
    return {
        str(p.relative_to(DOCS)): p.read_text()
        for p in DOCS.rglob("*.md")
        if not any(part in skip for part in p.relative_to(DOCS).parts)
    }


def site_pages() -> dict[str, str]:
    """Every markdown page of a build: the files under docs/ and the generated ones."""
    return {**generated(), **hand_written()}


def commands_named(text: str) -> set[tuple[str, ...]]:
    """The command paths that ``droneoffline ...`` in the code of a markdown text names.

    A word after a group that is none of its commands is kept, so that naming a command
    that does not exist fails its ``--help``.
    """
    root = typer.main.get_command(build_app())
    found: set[tuple[str, ...]] = set()
    for code in CODE.findall(text):
        for match in MENTION.finditer(code):
            command: Any = root
            path: list[str] = []
            for word in match.group(1).split():
                if not hasattr(command, "commands"):
                    break
                path.append(word)
                command = command.commands.get(word)
                if command is None:
                    break
            found.add(tuple(path))
    return found


def all_named() -> list[tuple[str, ...]]:
    texts = [README.read_text(), *site_pages().values()]
    return sorted(set().union(*(commands_named(t) for t in texts)))


def test_the_mention_parser_finds_commands_and_unknown_words() -> None:
    text = (
        "Run `droneoffline datasets verify hover-expert-v0` or\n```\n.venv/bin/droneoffline nosuch --x\n```"
    )
    assert commands_named(text) == {("datasets", "verify"), ("nosuch",)}
    assert commands_named("prose droneoffline train, not code") == set()
    assert commands_named("`author = {The droneoffline authors}`") == set()


@pytest.mark.parametrize("path", all_named(), ids=lambda p: " ".join(p) or "droneoffline")
def test_every_command_named_answers_help(path: tuple[str, ...]) -> None:
    result = CliRunner().invoke(build_app(), [*path, "--help"])
    assert result.exit_code == 0, f"droneoffline {' '.join(path)} --help: {result.output}"


def test_every_recipe_has_a_page_with_its_hash_licence_and_citation() -> None:
    import catalogue  # noqa: PLC0415  (docs/_scripts)

    pages = generated()
    checksums = read_checksums(ROOT / "datasets")
    recipes = load_recipes(ROOT / "datasets")
    assert recipes
    index = pages["datasets/index.md"]
    cite = (DOCS / "_snippets" / "cite.md").read_text().strip()
    for did, recipe in recipes.items():
        if recipe.renamed is not None:  # listed under its new name's page and the index's renamed table
            assert f"`{did.alias}`" in index and did.alias in pages[catalogue.page_path(recipe.renamed)]
            continue
        page = pages[catalogue.page_path(did)]
        assert f"# {did.alias}\n" in page
        assert did.full in page
        if did.alias in checksums:
            assert checksums[did.alias] in page
        assert "CC BY 4.0" in page
        assert cite in page
        assert f"({did.task}/{did.kind}-v{did.version}.md)" in index


def test_a_new_recipe_gets_a_page(tmp_path: Path) -> None:
    import catalogue  # noqa: PLC0415  (docs/_scripts)

    recipes = tmp_path / "datasets"
    shutil.copytree(ROOT / "datasets", recipes)
    (recipes / "takeoff-expert-v7.toml").write_text(
        'task = "takeoff"\nkind = "expert"\nteacher = "pid:std=0.1"\nnoise = 0.1\nepisodes = 3\nseed = 9\n'
    )
    pages = catalogue.pages(recipes_dir=recipes)
    page = pages["datasets/takeoff/expert-v7.md"]
    assert "No card is committed" in page
    assert "9 to 11" in page
    assert "(takeoff/expert-v7.md)" in pages["datasets/index.md"]


def test_card_figures_reach_the_page() -> None:
    import catalogue  # noqa: PLC0415  (docs/_scripts)

    card = catalogue.read_card(ROOT / "datasets" / "hover-expert-v0.md")
    assert card is not None and card.rows
    page = generated()["datasets/hover/expert-v0.md"]
    for key, value in card.rows.items():
        if key not in catalogue._SPEC_ROWS:
            assert f"| {key} | {value} |" in page


def test_the_teachers_page_flies_every_pid_and_shipped_sac_teacher_of_each_task() -> None:
    from droneoffline import envs  # noqa: PLC0415
    from droneoffline.teachers import shipped_sac_teachers  # noqa: PLC0415

    page = generated()["teachers.md"]
    shipped = set(shipped_sac_teachers())
    for task in envs.TASKS:
        assert f"| {task} | `pid` | mean |" in page and f"| {task} | `pid:std=0.1` | sampled |" in page
        assert (f"| {task} | `sac:{task}` | mean |" in page) == (task in shipped)
    from droneoffline.teachers import SHIPPED_DIR  # noqa: PLC0415

    records = sorted(SHIPPED_DIR.glob("*.json"))
    assert len(records) == len(shipped) // 2  # a record a run, which ships sac:NAME and sac:NAME-medium
    for record in records:  # a task's other runs (datasets from-teach --name) too
        run = json.loads(record.read_text())
        assert f"| {run['task']} | `sac:{record.stem}` | mean |" in page
        assert f"| {run['task']} | `sac:{record.stem}` | {run['seed']} | {run['steps']:,} |" in page
    missing = [t for t in envs.TASKS if t not in shipped]
    if missing:
        assert f"No SAC teacher is shipped yet for {', '.join(missing)}." in page
    rows = re.findall(r"^\| hover \| `pid` \| mean \| (\d+)% \| (\d+)% \|", page, flags=re.M)
    assert rows == [("100", "0")]  # measured by the build: the expert flies hover every time


def _broken_links(pages: dict[str, str], files: set[str]) -> list[str]:
    broken = []
    for name, text in pages.items():
        prose = re.sub(r"```.*?```", "", text, flags=re.S)
        for target in LINK.findall(prose):
            if re.match(r"[a-z]+:", target) or target.startswith("#"):
                continue
            path = target.split("#")[0]
            resolved = os.path.normpath(os.path.join(os.path.dirname(name), path))
            if resolved not in files:
                broken.append(f"{name}: {target}")
    return broken


def test_no_internal_link_is_broken() -> None:
    pages = site_pages()
    assets = {str(p.relative_to(DOCS)) for p in DOCS.rglob("*") if p.is_file()}
    assert _broken_links(pages, set(pages) | assets) == []


def test_the_link_check_finds_a_broken_link() -> None:
    pages = {"a/b.md": "see [c](../c.md) and [d](d.md#x) and [web](https://example.org)"}
    assert _broken_links(pages, {"a/b.md", "c.md"}) == ["a/b.md: d.md#x"]


def _repository_files() -> set[str]:
    """The files a link may point at, relative to the root; the folders of the environment and
    of builds are left out (another test worker may be making or removing them meanwhile)."""
    skip = {".git", ".venv", "build", "site", ".demo", ".pytest_cache", ".mypy_cache", ".ruff_cache"}
    found = set()
    for folder, subfolders, names in os.walk(ROOT):  # a folder gone meanwhile is passed over
        subfolders[:] = [d for d in subfolders if d not in skip and not d.endswith(".egg-info")]
        found |= {str((Path(folder) / name).relative_to(ROOT)) for name in names}
    return found


def test_readme_is_short_and_its_links_resolve() -> None:
    text = README.read_text()
    assert len(text) <= README_LIMIT
    files = _repository_files()
    # pages that the build stands in for until the changes that write them land
    files |= {"docs/" + name for name in ("results.md", "getting-data.md")}
    assert _broken_links({"README.md": text}, files) == []


def test_readme_carries_the_same_citation_as_the_pages() -> None:
    cite = (DOCS / "_snippets" / "cite.md").read_text().strip()
    assert cite in README.read_text()
    assert cite in (DOCS / "citing.md").read_text()


def test_citation_file_names_the_package_version() -> None:
    version = droneoffline.__version__
    cff = (ROOT / "CITATION.cff").read_text()
    assert re.search(r"^cff-version: 1\.2\.0$", cff, re.M)
    assert re.search(rf"^version: \"?{re.escape(version)}\"?$", cff, re.M)
    assert f"## [{version}]" in (ROOT / "CHANGELOG.md").read_text()
    for page in (README, DOCS / "citing.md", DOCS / "_snippets" / "cite.md"):
        # every BibTeX entry names the release the package is
        assert re.findall(r"version = \{([^}]*)\}", page.read_text()) == [version], page
    cffconvert = shutil.which("cffconvert", path=str(Path(sys.executable).parent))
    if cffconvert:
        subprocess.run([cffconvert, "--validate", "-i", str(ROOT / "CITATION.cff")], check=True)


@pytest.mark.slow
def test_the_site_builds_strict_without_broken_links(tmp_path: Path) -> None:
    mkdocs = Path(sys.executable).parent / "mkdocs"
    if not mkdocs.exists():
        pytest.skip("the docs extra is not installed (make docs installs it)")
    env = {**os.environ, "DRONEOFFLINE_DOCS_GIFS": "none", "NO_MKDOCS_2_WARNING": "1"}
    site = tmp_path / "site"
    subprocess.run([str(mkdocs), "build", "--strict", "-d", str(site)], cwd=ROOT, env=env, check=True)
    broken = []
    for page in site.rglob("*.html"):
        if page.name == "404.html":  # served from any depth, so its links are absolute
            continue
        for href in re.findall(r'(?:href|src)="([^"#?]+)', page.read_text()):
            if re.match(r"[a-z]+:|//", href):
                continue
            target = (page.parent / href).resolve()
            if not (target.exists() or (target / "index.html").exists()):
                broken.append(f"{page.relative_to(site)}: {href}")
    assert broken == []


def _protocol_datasets(text: str) -> list[str]:
    block = re.search(r"<!-- protocol datasets:.*?-->\n(.*?)<!-- end of protocol datasets -->", text, re.S)
    assert block is not None, "docs/protocol.md has no protocol datasets block"
    return re.findall(r"^- `([^`]+)`$", block.group(1), re.M)


def test_the_protocols_datasets_are_the_reference_tables() -> None:
    import tomllib  # noqa: PLC0415

    table = tomllib.loads((ROOT / "benchmarks" / "table.toml").read_text())
    named = _protocol_datasets((DOCS / "protocol.md").read_text())
    assert named == table["group"][0]["datasets"]
    assert _protocol_datasets("<!-- protocol datasets: x -->\n- `a`\n<!-- end of protocol datasets -->") == [
        "a"
    ]


def test_the_scenarios_pages_prose_figures_are_the_shipped_measurement() -> None:
    shipped = json.loads((ROOT / "droneoffline" / "envs" / "scenario_references.json").read_text())
    page = " ".join((DOCS / "scenarios.md").read_text().split())
    holding = {float(s): v for s, v in shipped["payload_holding"]["scales"].items()}
    heavy = sorted(s for s in holding if s > 1)
    held = max(s for s in heavy if all(holding[h]["crashes"] == 0 for h in heavy if h <= s))
    first_crash = min(s for s in heavy if holding[s]["crashes"] > 0)
    light_crash = max(s for s in holding if s < 1 and holding[s]["crashes"] > 0)
    outside = min(s for s in heavy if holding[s]["success"] < shipped["keep_success"])
    hd = shipped["nominal"]["hover_downfall"]
    phrases = [
        f"FILE.json` ({shipped['seconds']} s on one core for the shipped file, its `seconds`",
        f"hold a payload up to about {held:.2f} times its mass",
        f"no crash up to a scale of {held:.2f}, crashes from {first_crash:.2f}; lighter, crashes from "
        f"{light_crash:.2f} down",
        f"at a scale of {outside:.2f} it ends outside hover's success radius (success "
        f"{holding[outside]['success']:.0%}, final distance {holding[outside]['final_distance']:.2f} m)",
        f"nominal success is {hd['success']:.0%} ({hd['teacher_success']:.0%} for the teacher's",
    ]
    missing = [p for p in phrases if p not in page]
    assert not missing, f"docs/scenarios.md should say (from scenario_references.json): {missing}"
    # "the ablation's ADV-CQL models lose more in it than in any other scenario": the first of the
    # generated ranking under the ablation note's robustness table
    ablation = " ".join((DOCS / "notes" / "advice-ablation.md").read_text().split())
    ranking = re.search(r"normalised points\), largest first: ([a-z-]+) ", ablation)
    assert ranking is not None and ranking.group(1) == "offset-payload"
    assert "the ablation's ADV-CQL models lose more in it than in any other scenario" in page


def test_the_scenarios_page_shows_the_measured_table() -> None:
    page = (DOCS / "scenarios.md").read_text()
    block = re.search(r"<!-- scenarios table:.*?-->\n(.*?)\n<!-- end of scenarios table -->", page, re.S)
    assert block is not None, "docs/scenarios.md has no scenarios table block"
    shown = CliRunner().invoke(build_app(), ["envs", "scenarios", "--markdown"])
    assert shown.exit_code == 0, shown.output
    assert block.group(1).strip() == shown.stdout.strip(), (
        "docs/scenarios.md's table is not `droneoffline envs scenarios --markdown`: paste it again"
    )


def test_the_algorithms_pages_python_config_is_the_presets_and_a_bare_config_is_not() -> None:
    page = (DOCS / "algorithms" / "index.md").read_text()
    block = next(b for b in re.findall(r"```python\n(.*?)```", page, re.S) if "make_config" in b)
    scope: dict[str, Any] = {}
    exec(block, scope)  # the page's own lines: the registry's config at the cpu preset, built
    from droneoffline.algos import ADVCQLConfig, registry  # noqa: PLC0415  (d3rlpy: slow to import)

    preset = registry.get("adv-cql").preset_kwargs("cpu")
    made = scope["config"]
    assert (
        (made.advice, made.advice_temperature)
        == ("marginal", True)
        == (preset["advice"], preset["advice_temperature"])
    )
    # "a bare ADVCQLConfig(...) is not the same thing": the first implementation's advice
    bare = ADVCQLConfig(task="hover", teacher="pid:std=0.1")
    assert (bare.advice, bare.advice_temperature, bare.update) == ("state", False, "d3rlpy")
