"""``config/foxglove/hexapod.json``, the Foxglove layout, against the graph: every topic it
shows is one a demo run logs (with messages), every message path finds a number in them, every
``/studio_script/`` topic is the output of one of its user scripts, and the file is what
``hexapod_control.foxglove_layout`` writes from the preset (so its leg limits are the robot's).
"""

from __future__ import annotations

import json
import re
from pathlib import Path

from hexapod_control.foxglove_layout import SCRIPT_PREFIX, layout_json
from hexapod_sim.mcap_log import LogReader, decoded_messages

ROOT = Path(__file__).resolve().parents[1]
LAYOUT = ROOT / 'config' / 'foxglove' / 'hexapod.json'
_STEP = re.compile(r'\.([A-Za-z_][A-Za-z0-9_]*)|\[(\d+)\]')


def _split_path(path: str) -> tuple[str, str]:
    """``/ns/topic.field[0].x`` -> (``/ns/topic``, ``.field[0].x``)."""
    m = re.match(r'^(/[A-Za-z0-9_/]+)(.*)$', path)
    assert m, path
    return m.group(1), m.group(2)


def _value(msg, fields: str):
    """Follow a Foxglove message path's ``.field`` and ``[i]`` steps (the subset this layout
    uses) into a decoded message."""
    consumed = ''.join(m.group(0) for m in _STEP.finditer(fields))
    assert consumed == fields, f'unsupported message path syntax {fields!r}'
    for m in _STEP.finditer(fields):
        msg = getattr(msg, m.group(1)) if m.group(1) else msg[int(m.group(2))]
    return msg


def _references(layout: dict) -> tuple[dict[str, set[str]], dict[str, dict]]:
    """{topic: message paths (fields) shown}, {script output topic: its user node}."""
    shown: dict[str, set[str]] = {}
    for panel_id, config in layout['configById'].items():
        kind = panel_id.split('!')[0]
        if kind == '3D':
            for topic in config['topics']:
                shown.setdefault(topic, set())
        elif kind == 'Plot':
            for series in config['paths']:
                topic, fields = _split_path(series['value'])
                shown.setdefault(topic, set()).add(fields)
        elif kind == 'DiagnosticSummary':
            shown.setdefault(config['topicToRender'], set())
        elif kind == 'RawMessages':
            shown.setdefault(_split_path(config['topicPath'])[0], set())
        else:
            raise AssertionError(f'panel {panel_id}: not checked by this test')
    outputs = {}
    for node in layout['userNodes'].values():
        source = node['sourceCode']
        output = re.search(r'export const output = "([^"]+)"', source).group(1)
        inputs = re.search(r'export const inputs = \[([^\]]*)\]', source).group(1)
        for topic in re.findall(r'"([^"]+)"', inputs):
            shown.setdefault(topic, set())
        outputs[output] = node
    return shown, outputs


def test_the_layout_file_is_the_generated_one():
    assert LAYOUT.read_text(encoding='utf-8') == layout_json(), (
        'config/foxglove/hexapod.json is stale: python -m hexapod_control.foxglove_layout'
    )


def test_every_topic_of_the_layout_is_in_a_demo_log(graph):
    metrics = graph.run(layout='composed', program='demo_program.yaml', duration=1.0)
    layout = json.loads(LAYOUT.read_text(encoding='utf-8'))
    shown, outputs = _references(layout)
    scripts = {t: f for t, f in shown.items() if t.startswith(SCRIPT_PREFIX)}
    assert set(scripts) == set(outputs), 'a plotted /studio_script/ topic no script writes'
    for topic, fields in scripts.items():
        source = outputs[topic]['sourceCode']
        for f in fields:
            name = f.lstrip('.').split('[')[0].split('.')[0]
            assert re.search(rf'\b{name}\b', source), f'{topic}{f}: the script has no {name}'
    with LogReader(metrics['log']) as reader:
        logged = {t: i.message_count for t, i in reader.topics.items()}
        missing = sorted(t for t in shown if t not in scripts and not logged.get(t))
        assert not missing, f'shown by the layout, not in the demo log: {missing}'
        for topic, paths in shown.items():
            if topic in scripts or not paths:
                continue
            _, msg = next(iter(decoded_messages(reader, topic)))
            for fields in paths:
                value = _value(msg, fields)
                assert isinstance(value, int | float), f'{topic}{fields} = {value!r}'
    assert len(shown) >= 12, sorted(shown)
