"""Topic payloads: exact round trips, and refusal of malformed or hostile messages."""

import json

from macn_nav.events import Decision, EpisodeEvent, PayloadError, WeightsUpdate
import pytest

DECISION = Decision(scan_stamp=(12, 345678901), action=3, probabilities=(0.1, 0.2, 0.3, 0.4),
                    value=-2.5, weights_version='circuit-0001', episode=2, step=17,
                    episode_start=False, greedy=True)
EVENT = EpisodeEvent(event='goal', episode=4, steps=211, stamp=(100, 5), pose=(1.0, -2.0, 0.5))
UPDATE = WeightsUpdate(checkpoint='/tmp/w.safetensors', version='v7', reason='rollback',
                       when='now')


@pytest.mark.parametrize('payload', [DECISION, EVENT, UPDATE,
                                     EpisodeEvent('start', 0, 0, (0, 0), None)])
def test_round_trip_is_exact(payload):
    assert type(payload).from_json(payload.to_json()) == payload


def test_end_events_end_episodes():
    assert EVENT.ends_episode
    assert not EpisodeEvent('start', 0, 0, (0, 0), None).ends_episode


def mutated(payload, **changes):
    data = json.loads(payload.to_json())
    data.update(changes)
    return json.dumps(data)


@pytest.mark.parametrize('text, message', [
    ('not json', 'not JSON'),
    ('[1, 2]', 'keys'),
    ('x' * 70000, 'bytes'),
    (mutated(DECISION, action=9), 'action'),
    (mutated(DECISION, action=True), 'action'),
    (mutated(DECISION, probabilities=[0.5, 0.6]), 'sum'),
    (mutated(DECISION, probabilities=[1.0]), 'probabilities'),
    (mutated(DECISION, value=None), 'value'),
    (mutated(DECISION, scan_stamp=[1.5, 0]), 'scan_stamp'),
    (mutated(DECISION, scan_stamp=[1, 10 ** 9]), 'scan_stamp'),
    (mutated(DECISION, greedy='yes'), 'greedy'),
    (mutated(DECISION, extra=1), 'keys'),
    (mutated(DECISION).replace('-2.5', 'NaN'), 'value'),
    (mutated(DECISION).replace('-2.5', 'Infinity'), 'value'),
])
def test_bad_decisions_are_refused(text, message):
    with pytest.raises(PayloadError, match=message):
        Decision.from_json(text)


@pytest.mark.parametrize('text', [
    mutated(EVENT, event='explode'), mutated(EVENT, pose=[1, 2]), mutated(EVENT, steps=-1),
    mutated(UPDATE, reason='because'), mutated(UPDATE, when='later'),
    mutated(UPDATE, checkpoint=7), mutated(UPDATE, checkpoint='p' * 5000),
])
def test_bad_events_and_updates_are_refused(text):
    payload_type = EpisodeEvent if '"event"' in text else WeightsUpdate
    with pytest.raises(PayloadError):
        payload_type.from_json(text)
