"""docs/config.md: generated from the config dataclasses, complete, and up to date."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Optional

from omegaconf import OmegaConf

from experiments.config import ExperimentConfig
from experiments.config_reference import (
    REFERENCE_PATH,
    docstring_fields,
    field_docs,
    main,
    render_reference,
    sections,
    undocumented_keys,
)


def test_reference_is_up_to_date():
    assert REFERENCE_PATH.read_text() == render_reference(), "docs/config.md is out of date: run `make config-docs`"
    assert main(["--check"]) == 0


def test_every_key_is_documented_and_listed():
    assert undocumented_keys() == []
    listed = {k.key for s in sections() for k in s.keys}
    leaves = set()

    def walk(node, prefix=""):
        for key, value in node.items():
            full = f"{prefix}{key}"
            child = node._get_node(key)
            if OmegaConf.is_dict(child) and child._is_none():  # an optional section, off: a key and its schema's keys
                leaves.add(full)
                walk(OmegaConf.structured(child._metadata.ref_type), full + ".")
            elif OmegaConf.is_dict(value):
                walk(value, full + ".")
            else:
                leaves.add(full)

    walk(OmegaConf.structured(ExperimentConfig))
    assert listed == leaves
    text = render_reference()
    assert '| `trainer.accelerator` | `str` | `"cpu"` | paper: `"auto"` |' in text
    assert "| `canonicalizer.optim.lr` | `float` | `0.001` |" in text


@dataclass
class _Documented:
    """A test section.

    Fields:
        alpha: the first
            field, on two lines.
        beta, gamma: two fields at once.

    Other text.
    """

    alpha: int = 1
    beta: float = 0.5
    gamma: Optional[str] = None  # noqa: UP045 - the reference prints the annotation as written
    delta: list[int] = field(default_factory=list)  # from the comment
    epsilon: int = 0


def test_both_doc_conventions_are_read_and_gaps_reported():
    assert docstring_fields(_Documented) == {
        "alpha": "the first field, on two lines.",
        "beta": "two fields at once.",
        "gamma": "two fields at once.",
    }
    docs = field_docs(_Documented)
    assert docs["delta"] == "from the comment" and "epsilon" not in docs
    assert undocumented_keys(_Documented) == ["epsilon"]
    text = render_reference(_Documented)
    assert "| `gamma` | `Optional[str]` | `null` |  | two fields at once. |" in text
    assert "| `delta` | `list[int]` | `[]` |  | from the comment |" in text


def test_check_fails_on_a_stale_file(tmp_path):
    stale = tmp_path / "config.md"
    stale.write_text("# old\n")
    assert main(["--check", "--out", str(stale)]) == 1
    assert main(["--out", str(stale)]) == 0 and main(["--check", "--out", str(stale)]) == 0
