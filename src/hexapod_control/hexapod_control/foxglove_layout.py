"""The Foxglove layout of this graph (``config/foxglove/hexapod.json``), written from the robot
preset, so that the leg limits it draws are the machine's.

    python -m hexapod_control.foxglove_layout [--preset inria_left_hand] [--namespace hexapod]
                                              [--out config/foxglove/hexapod.json]

In Foxglove: Layouts, "Import from file...", then open a log (``runs/*.mcap``) or the live view
(``bringup --with foxglove``, "Open connection", Foxglove WebSocket, ``ws://127.0.0.1:8765``):
the topic names and the time axis (sim time, the header stamps) are the same in both.

Panels: a 3D scene in ``hexapod_base`` (the plant's ``visualization/markers`` with the true and
the estimated pose), the tracking (reference, estimate and truth; position and orientation
errors), the six leg lengths and forces with their limits, the guard's margins, the loop's
latency, ``/diagnostics`` and the guard's verdicts, and the trajectory's statuses. What
Foxglove cannot plot directly (numbers inside DiagnosticStatus strings, errors matched by
stamp, constant limits) comes from small user scripts in the layout, whose outputs are
``/studio_script/...`` topics.

The format is the one Foxglove exports and imports (``configById`` of ``<Panel>!<id>``, a
``layout`` tree of splits, ``userNodes``, ``globalVariables``, ``playbackConfig``). No ROS
import.
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Sequence
from pathlib import Path

from hexapod_kinematics.geometry import load_preset, repository_config_dir

DEFAULT_PRESET = 'inria_left_hand'
SCRIPT_PREFIX = '/studio_script/'
LEGS = range(6)
COLORS = ('#1f77b4', '#ff7f0e', '#2ca02c', '#d62728', '#9467bd', '#8c564b')

GUARD_LAYERS = (  # guard/state "guard/layers" keys, the unit of their margin, series label
    ('workspace', 'mm', 'workspace [mm]'),
    ('leg_stroke', 'mm', 'leg stroke [mm]'),
    ('leg_interference', 'mm', 'leg interference [mm]'),
    ('joint_angle', 'deg', 'joint angle [deg]'),
)
"""The singularity layer's worst criterion changes (a static force in N, or a conditioning):
the layout plots its numbers 1/κ(J⁻¹) and σ_min instead; the actuator layer's margin is the
force plot's distance to its limit lines. The Diagnostics panel shows every layer's text."""

_TRACKING_SCRIPT = """\
// Tracking errors of the platform, matched by header stamp (as `report` does): the truth
// against the reference of the same tick, and the estimate against the truth. The three
// arrive in any order; a pair is reported when its second message arrives.
import { Input } from "./types";

type Pose = { p: [number, number, number]; q: [number, number, number, number] };
type Output = {
  header: { stamp: unknown; frame_id: string };
  position_error_um?: number;
  orientation_error_urad?: number;
  estimate_error_um?: number;
};

export const inputs = ["{ns}/platform/reference_safe", "{ns}/platform/pose_estimate",
  "{ns}/platform/pose_truth"];
export const output = "{script}/tracking_error";

const KEEP = 2000;  // stamps remembered per stream
const poses: Record<string, Map<string, Pose>> = {
  reference: new Map(), estimate: new Map(), truth: new Map(),
};

function key(stamp: any): string {
  return `${stamp.sec}.${stamp.nanosec ?? stamp.nsec}`;
}

function remember(stream: string, k: string, pose: Pose): void {
  const map = poses[stream];
  map.set(k, pose);
  if (map.size > KEEP) {
    map.delete(map.keys().next().value as string);
  }
}

function angle(a: Pose["q"], b: Pose["q"]): number {
  // angle of the rotation from a to b: 2 atan2(|v|, |w|) of conj(a) * b
  const [ax, ay, az, aw] = [-a[0], -a[1], -a[2], a[3]];
  const [bx, by, bz, bw] = b;
  const w = aw * bw - ax * bx - ay * by - az * bz;
  const x = aw * bx + bw * ax + ay * bz - az * by;
  const y = aw * by + bw * ay + az * bx - ax * bz;
  const z = aw * bz + bw * az + ax * by - ay * bx;
  return 2 * Math.atan2(Math.hypot(x, y, z), Math.abs(w));
}

function distance(a: Pose["p"], b: Pose["p"]): number {
  return Math.hypot(a[0] - b[0], a[1] - b[1], a[2] - b[2]);
}

export default function script(
  event:
    | Input<"{ns}/platform/reference_safe">
    | Input<"{ns}/platform/pose_estimate">
    | Input<"{ns}/platform/pose_truth">,
): Output | undefined {
  const msg: any = event.message;
  let stream: string;
  let pose: Pose;
  if (event.topic === "{ns}/platform/reference_safe") {
    const tf = msg.points?.[0]?.transforms?.[0];
    if (!tf) {
      return undefined;
    }
    const t = tf.translation, r = tf.rotation;
    stream = "reference";
    pose = { p: [t.x, t.y, t.z], q: [r.x, r.y, r.z, r.w] };
  } else {
    const p = msg.pose.position, o = msg.pose.orientation;
    stream = event.topic === "{ns}/platform/pose_truth" ? "truth" : "estimate";
    pose = { p: [p.x, p.y, p.z], q: [o.x, o.y, o.z, o.w] };
  }
  const k = key(msg.header.stamp);
  remember(stream, k, pose);
  const truth = poses.truth.get(k);
  if (!truth) {
    return undefined;
  }
  const out: Output = { header: { stamp: msg.header.stamp, frame_id: "hexapod_base" } };
  const reference = poses.reference.get(k);
  const estimate = poses.estimate.get(k);
  if (reference && (stream === "reference" || stream === "truth")) {
    out.position_error_um = distance(truth.p, reference.p) * 1e6;
    out.orientation_error_urad = angle(reference.q, truth.q) * 1e6;
  }
  if (estimate && (stream === "estimate" || stream === "truth")) {
    out.estimate_error_um = distance(estimate.p, truth.p) * 1e6;
  }
  return Object.keys(out).length > 1 ? out : undefined;
}
"""

_LIMITS_SCRIPT = """\
// The stroke and force limits of the legs (the robot preset's), beside every joint state, so
// that the length and force plots draw them as lines.
import { Input } from "./types";

export const inputs = ["{ns}/legs/joint_states"];
export const output = "{script}/leg_limits";

const LENGTH_MIN = {length_min};  // m, limits.leg_length_min
const LENGTH_MAX = {length_max};  // m, limits.leg_length_max
const FORCE_MAX = {force_max};  // N, the smallest of limits.leg_force_max

export default function script(event: Input<"{ns}/legs/joint_states">) {
  return {
    header: event.message.header,
    length_min: LENGTH_MIN,
    length_max: LENGTH_MAX,
    force_max: FORCE_MAX,
    force_min: -FORCE_MAX,
  };
}
"""

_GUARD_SCRIPT = """\
// The guard's margin per layer, as numbers: guard/state carries them in DiagnosticStatus
// strings ("ok; worst ...: margin 32.000 mm").
import { Input } from "./types";

export const inputs = ["{ns}/guard/state"];
export const output = "{script}/guard_margins";

const LAYERS: Record<string, string> = {layers};  // layer -> the unit of its margin
const MARGIN = /margin (-?[0-9.]+(?:e[-+]?[0-9]+)?) ([A-Za-z]+)/;

export default function script(event: Input<"{ns}/guard/state">) {
  const layers = event.message.status.find((s: any) => s.name === "guard/layers");
  if (!layers) {
    return undefined;
  }
  const out: Record<string, unknown> = { header: event.message.header };
  for (const kv of layers.values as any[]) {
    const m = kv.key in LAYERS ? MARGIN.exec(kv.value) : null;
    if (m && m[2] === LAYERS[kv.key]) {
      out[kv.key] = Number(m[1]);
    } else if (kv.key === "inverse_condition" || kv.key === "sigma_min") {
      out[kv.key] = Number(kv.value);
    }
  }
  return out;
}
"""

_LOOP_SCRIPT = """\
// The loop's latency and misses from the plant's /diagnostics status (numbers in strings):
// the window since the previous status.
import { Input } from "./types";

export const inputs = ["/diagnostics"];
export const output = "{script}/loop";

export default function script(event: Input<"/diagnostics">) {
  const plant = event.message.status.find((s: any) => s.name === "plant");
  if (!plant) {
    return undefined;
  }
  const values: Record<string, string> = {};
  for (const kv of plant.values as any[]) {
    values[kv.key] = kv.value;
  }
  return {
    header: event.message.header,
    latency_p50_us: Number(values["window_latency_p50_us"]),
    latency_p99_us: Number(values["window_latency_p99_us"]),
    window_misses: Number(values["window_misses"]),
    deadline_misses: Number(values["deadline_misses"]),
  };
}
"""


def _fill(template: str, **values: str) -> str:
    for name, value in values.items():
        template = template.replace('{' + name + '}', value)
    return template


def _series(value: str, label: str, color: str | None = None, dashed: bool = False) -> dict:
    s = {
        'value': value,
        'enabled': True,
        'timestampMethod': 'headerStamp',
        'label': label,
    }
    if color:
        s['color'] = color
    if dashed:
        s['lineSize'] = 1
    return s


def _plot(title: str, series: list[dict], **extra) -> dict:
    return {
        'title': title,
        'paths': series,
        'showXAxisLabels': True,
        'showYAxisLabels': True,
        'showLegend': True,
        'legendDisplay': 'floating',
        'showPlotValuesInLegend': False,
        'isSynced': True,
        'xAxisVal': 'timestamp',
        'sidebarDimension': 240,
        **extra,
    }


def _split(direction: str, first, second, percentage: float = 50.0) -> dict:
    return {
        'direction': direction,
        'first': first,
        'second': second,
        'splitPercentage': percentage,
    }


def build_layout(preset_name: str = DEFAULT_PRESET, namespace: str = 'hexapod') -> dict:
    """The layout as a JSON-ready dict, limits from ``preset_name``, topics under
    ``/<namespace>``."""
    preset = load_preset(preset_name)
    g = preset.geometry
    ns = '/' + namespace.strip('/') if namespace.strip('/') else ''
    script = SCRIPT_PREFIX + (namespace.strip('/') or 'graph')
    lo, hi = g.leg_length_min.tolist(), g.leg_length_max.tolist()
    # the smallest of the legs' force limits (one line; they are equal in the presets here)
    force_max = float(min(preset.limits.get('leg_force_max', [0.0])))
    uniform = len(set(lo)) == 1 and len(set(hi)) == 1
    js = f'{ns}/legs/joint_states'
    cmd = f'{ns}/legs/effort_command'
    ref = f'{ns}/platform/reference_safe.points[0].transforms[0].translation'
    est = f'{ns}/platform/pose_estimate.pose.position'
    truth = f'{ns}/platform/pose_truth.pose.position'

    tracking = []
    for axis, color in zip('xyz', COLORS[:3], strict=True):
        tracking += [
            _series(f'{ref}.{axis}', f'{axis} reference', color, dashed=True),
            _series(f'{est}.{axis}', f'{axis} estimate', color),
            _series(f'{truth}.{axis}', f'{axis} truth', color),
        ]
    errors = [
        _series(f'{script}/tracking_error.position_error_um', 'truth - reference [µm]'),
        _series(f'{script}/tracking_error.estimate_error_um', 'estimate - truth [µm]'),
        _series(f'{script}/tracking_error.orientation_error_urad', 'orientation [µrad]'),
    ]
    lengths = [_series(f'{js}.position[{i}]', f'leg_{i + 1}', COLORS[i]) for i in LEGS]
    forces = [_series(f'{js}.effort[{i}]', f'leg_{i + 1} applied', COLORS[i]) for i in LEGS]
    forces += [
        _series(f'{cmd}.effort[{i}]', f'leg_{i + 1} commanded', COLORS[i], dashed=True)
        for i in LEGS
    ]
    limits = f'{script}/leg_limits'
    if uniform:
        lengths += [
            _series(f'{limits}.length_min', 'stroke min', '#000000', dashed=True),
            _series(f'{limits}.length_max', 'stroke max', '#000000', dashed=True),
        ]
    else:
        for i in LEGS:
            lengths += [
                _series(f'{limits}.length_min[{i}]', f'leg_{i + 1} min', COLORS[i], dashed=True),
                _series(f'{limits}.length_max[{i}]', f'leg_{i + 1} max', COLORS[i], dashed=True),
            ]
    if force_max > 0:
        forces += [
            _series(f'{limits}.force_min', 'force limit', '#000000', dashed=True),
            _series(f'{limits}.force_max', 'force limit', '#000000', dashed=True),
        ]
    margins = f'{script}/guard_margins'
    geometric = [_series(f'{margins}.{key}', label) for key, _, label in GUARD_LAYERS]
    singularity = [
        _series(f'{margins}.inverse_condition', '1/κ(J⁻¹)'),
        _series(f'{margins}.sigma_min', 'σ_min(J⁻¹)'),
    ]
    loop = [
        _series(f'{script}/loop.latency_p50_us', 'latency p50 [µs]'),
        _series(f'{script}/loop.latency_p99_us', 'latency p99 [µs]'),
        _series(f'{script}/loop.window_misses', 'misses since the last status'),
    ]

    three_d = {
        'cameraState': {
            'distance': 1.1,
            'perspective': True,
            'phi': 65.0,
            'thetaOffset': 35.0,
            'target': [0.0, 0.0, 0.3],
            'targetOffset': [0.0, 0.0, 0.0],
            'targetOrientation': [0.0, 0.0, 0.0, 1.0],
            'fovy': 45.0,
            'near': 0.01,
            'far': 100.0,
        },
        'followMode': 'follow-none',
        'followTf': 'hexapod_base',
        'scene': {'enableStats': False, 'transforms': {'showLabel': True}},
        'transforms': {'frame:hexapod_base': {'visible': True}},
        'topics': {
            f'{ns}/visualization/markers': {'visible': True},
            f'{ns}/platform/pose_truth': {
                'visible': True,
                'type': 'axis',
                'axisScale': 0.05,
            },
            f'{ns}/platform/pose_estimate': {
                'visible': False,
                'type': 'arrow',
                'arrowScale': [0.05, 0.01, 0.01],
            },
        },
        'layers': {
            'grid': {
                'visible': True,
                'frameLocked': True,
                'label': 'Grid (0.1 m)',
                'instanceId': 'grid',
                'layerId': 'foxglove.Grid',
                'frameId': 'hexapod_base',
                'size': 1,
                'divisions': 10,
                'lineWidth': 1,
                'color': '#248eff',
                'position': [0, 0, 0],
                'rotation': [0, 0, 0],
                'order': 1,
            }
        },
        'imageMode': {},
    }
    config = {
        '3D!hexapod': three_d,
        'Plot!tracking': _plot('platform position: reference, estimate, truth [m]', tracking),
        'Plot!errors': _plot('tracking errors (matched by stamp)', errors),
        'Plot!lengths': _plot(
            'leg lengths [m] (legs/joint_states) and the stroke',
            lengths,
            minYValue=min(lo) - 0.005,
            maxYValue=max(hi) + 0.005,
        ),
        'Plot!forces': _plot('leg forces [N]: applied, commanded, limit', forces),
        'Plot!guard': _plot('guard margins (guard/state)', geometric),
        'Plot!singularity': _plot('guard: distance to singularity', singularity),
        'Plot!loop': _plot('loop latency (/diagnostics, plant)', loop),
        'DiagnosticSummary!diagnostics': {
            'topicToRender': '/diagnostics',
            'minLevel': 0,
            'pinnedIds': [],
            'hardwareIdFilter': '',
            'sortByLevel': True,
        },
        'DiagnosticSummary!guard': {
            'topicToRender': f'{ns}/guard/state',
            'minLevel': 0,
            'pinnedIds': [],
            'hardwareIdFilter': '',
            'sortByLevel': True,
        },
        'RawMessages!trajectory': {
            'topicPath': f'{ns}/trajectory/status',
            'diffEnabled': False,
            'diffMethod': 'custom',
            'diffTopicPath': '',
            'showFullMessageForDiff': False,
            'expansion': 'all',
        },
    }
    scripts = {
        'tracking': ('hexapod: tracking errors', _TRACKING_SCRIPT, {}),
        'limits': (
            'hexapod: leg limits',
            _LIMITS_SCRIPT,
            {
                'length_min': json.dumps(lo[0] if uniform else lo),
                'length_max': json.dumps(hi[0] if uniform else hi),
                'force_max': json.dumps(force_max),
            },
        ),
        'guard': (
            'hexapod: guard margins',
            _GUARD_SCRIPT,
            {'layers': json.dumps({k: unit for k, unit, _ in GUARD_LAYERS})},
        ),
        'loop': ('hexapod: loop latency', _LOOP_SCRIPT, {}),
    }
    user_nodes = {
        f'hexapod-{key}': {
            'name': name,
            'sourceCode': _fill(source, ns=ns, script=script, **values),
        }
        for key, (name, source, values) in scripts.items()
    }
    plots = _split(
        'column',
        _split('row', 'Plot!tracking', 'Plot!errors'),
        _split(
            'column',
            _split('row', 'Plot!lengths', 'Plot!forces'),
            _split(
                'row',
                _split('row', 'Plot!guard', 'Plot!singularity'),
                'Plot!loop',
                66.0,
            ),
            50.0,
        ),
        34.0,
    )
    side = _split(
        'column',
        '3D!hexapod',
        _split(
            'column',
            _split('row', 'DiagnosticSummary!diagnostics', 'DiagnosticSummary!guard'),
            'RawMessages!trajectory',
            60.0,
        ),
        60.0,
    )
    return {
        'configById': config,
        'globalVariables': {},
        'userNodes': user_nodes,
        'linkedGlobalVariables': [],
        'playbackConfig': {'speed': 1.0},
        'layout': _split('row', side, plots, 38.0),
    }


def layout_json(preset_name: str = DEFAULT_PRESET, namespace: str = 'hexapod') -> str:
    return json.dumps(build_layout(preset_name, namespace), indent=2, ensure_ascii=False) + '\n'


def main(argv: Sequence[str] | None = None) -> int:
    p = argparse.ArgumentParser(
        prog='python -m hexapod_control.foxglove_layout', description=__doc__.split('\n\n')[0]
    )
    p.add_argument('--preset', default=DEFAULT_PRESET, help='robot preset (name or path)')
    p.add_argument('--namespace', default='hexapod')
    p.add_argument('--out', default=None, help='default: config/foxglove/hexapod.json')
    opts = p.parse_args(list(sys.argv[1:] if argv is None else argv))
    if opts.out:
        out = Path(opts.out)
    else:
        out = (repository_config_dir() or Path('config')) / 'foxglove' / 'hexapod.json'
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(layout_json(opts.preset, opts.namespace), encoding='utf-8')
    print(f'layout: {out}')
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
