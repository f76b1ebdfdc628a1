"""Every TOML file shown in the docs is parsed by the reader it documents.

A sample that does not load teaches the wrong file format (docs/deploy.md's host config once failed on
``controller.ic.margin``, a field that does not exist). Each ```toml block in README.md and docs/*.md is
preceded by a marker ``<!-- toml: KIND -->`` naming its reader; a block without one fails here, so a
new sample cannot slip past.
"""

from __future__ import annotations

import re
from collections.abc import Callable
from pathlib import Path

import pytest

from bench.campaign.spec import load_campaign
from bench.hil_case import parse_case
from bench.scenario import load_scenario
from host.config import load_host_config
from host.model.arm import load_arm
from host.pose_bridge import DEFAULT_BODIES, load_calibration
from host.tasks.spec import load_task
from node_emulator.config import load_config

ROOT = Path(__file__).resolve().parents[2]
DOCS = [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]
# <!-- toml: KIND [NAME] -->: NAME tells one sample of a kind apart for a test that runs it (deploy-sample)
BLOCK = re.compile(r"(?:<!--\s*toml:\s*(?P<kind>[\w-]+)(?:\s+[\w-]+)?\s*-->\s*\n)?```toml\n(?P<body>.*?)```",
                   re.S)

def _campaign(path: Path) -> object:
    """A campaign sample names its scenarios as a file in bench/campaigns/ does (../scenarios/...)."""
    (path.parent / "scenarios").symlink_to(ROOT / "bench" / "scenarios")
    (path.parent / "campaigns").mkdir()
    sample = path.parent / "campaigns" / path.name
    sample.write_bytes(path.read_bytes())
    return load_campaign(sample)


READERS: dict[str, Callable[[Path], object]] = {
    "host-config": load_host_config,
    "task": load_task,
    "scenario": load_scenario,
    "hil-case": lambda p: parse_case(load_scenario(p), str(p)),
    "morphology": load_arm,
    "node-config": load_config,
    "pose-calibration": lambda p: load_calibration(p, load_arm("baseline"), DEFAULT_BODIES),
    "campaign": _campaign,
}


def _blocks() -> list[tuple[str, str | None, str]]:
    out = []
    for doc in DOCS:
        text = doc.read_text(encoding="utf-8")
        for m in BLOCK.finditer(text):
            line = text.count("\n", 0, m.start("body"))
            out.append((f"{doc.relative_to(ROOT)}:{line}", m.group("kind"), m.group("body")))
    return out


BLOCKS = _blocks()


def test_the_docs_show_toml_samples() -> None:
    kinds = {kind for _where, kind, _body in BLOCKS}
    assert {"host-config", "scenario", "hil-case"} <= kinds  # the samples this test was written for


@pytest.mark.parametrize(("where", "kind", "body"), BLOCKS, ids=[b[0] for b in BLOCKS])
def test_every_toml_sample_in_the_docs_loads(where: str, kind: str | None, body: str, tmp_path: Path) -> None:
    assert kind in READERS, (f"{where}: mark the block with <!-- toml: KIND --> on the line before, KIND one "
                             f"of {', '.join(READERS)}")
    path = tmp_path / "sample.toml"
    path.write_text(body, encoding="utf-8")
    READERS[kind](path)  # a ConfigError here names the field the doc got wrong
