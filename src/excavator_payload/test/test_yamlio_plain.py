"""yamlio's libyaml path reads a document as ruamel does, or leaves it to ruamel."""
from __future__ import annotations

from pathlib import Path

import pytest
from ruamel.yaml import YAML

from excavator_payload import yamlio

ROOT = Path(__file__).resolve().parents[1]


def ruamel(text: str) -> object:
    return YAML(typ='safe', pure=True).load(text)


def test_the_suites_files_take_the_fast_path_and_read_the_same(params_yaml: Path) -> None:
    files = [params_yaml, *sorted((ROOT / 'config').glob('*.yaml'))]
    for path in files:
        text = path.read_text()
        fast = yamlio._plain_load(text)
        assert fast is not yamlio._NOT_PLAIN, path
        assert repr(fast) == repr(ruamel(text)), path


@pytest.mark.parametrize('text', ['a: 1e5', 'a: -1.5e-05', 'a: 1.', 'a: +1', 'a: -.inf', 'a: .nan', 'a: yes',
                                  'a: Off', 'a: "017"', 'a: [1, 2.5, x, null, ~, TRUE]', 'a:', 'v: 0.1.0',
                                  'k: {20_deg_s: 1.5}', 'a: |\n  017\n'])
def test_plain_scalars_read_as_yaml_1_2(text: str) -> None:
    fast = yamlio._plain_load(text)
    assert fast is not yamlio._NOT_PLAIN
    assert repr(fast) == repr(ruamel(text))


@pytest.mark.parametrize('text', ['a: 017', 'a: .5', 'a: 0x1F', 'a: 1_000', 'a: 2001-12-14', 'a: =', 'a: 1\na: 2',
                                  'a: &x 1\nb: *x', 'a: !!str 1', '%YAML 1.1\n---\na: 1', 'a: [1, 2', 'b: {<<: {}}'])
def test_anything_in_doubt_is_left_to_ruamel(text: str) -> None:
    assert yamlio._plain_load(text) is yamlio._NOT_PLAIN
