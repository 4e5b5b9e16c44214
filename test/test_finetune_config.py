"""The learner's settings are the one source of its parameters, its params file and --config."""

from dataclasses import fields, replace

from macn_nav.finetune.config import (A2C_RANGES, GateConfig, LearnerConfig,
                                      LearnerNodeSettings, LearningError)
from macn_nav.finetune.parameters import (build_settings, field_docs, parameters,
                                          parse_assignment, read_params_file)
from macn_nav.nodes.learner_node import bag_main, declare_settings, SETTINGS
from macn_nav.rl.config import A2CConfig
import pytest
from rcl_interfaces.msg import ParameterDescriptor
import yaml

from ros_harness import REPO_ROOT  # noqa: I100 - test helper module

LEARNER_YAML = REPO_ROOT / 'params' / 'learner.yaml'
TABLE = {parameter.name: parameter for cls in SETTINGS for parameter in parameters(cls)}
NAMED_BEFORE = {
    'checkpoint', 'output_dir', 'step_reward', 'goal_reward', 'collision_reward',
    'rollout_steps', 'discount', 'reward_scale', 'learning_rate', 'max_grad_norm',
    'gate.episodes', 'gate.return_margin', 'gate.success_margin', 'end_grace',
    'publish_best_on_exit', 'torch_threads'}
"""learner_node's parameters before they were derived from the dataclasses."""


def test_every_field_is_a_parameter_with_its_docstring_default_and_range():
    fixed = {'imitation_weight', 'bootstrap_truncation', 'minibatches', 'exploration_persistence',
             'anchor_average'}
    a2c_names = {item.name for item in fields(A2CConfig)} - fixed
    assert set(TABLE) == ({item.name for item in fields(LearnerNodeSettings)} | a2c_names
                          | {'step_reward', 'goal_reward', 'collision_reward',
                             'success_annealing_from', 'success_annealing_window'}
                          | {f'gate.{item.name}' for item in fields(GateConfig)})
    assert NAMED_BEFORE <= set(TABLE)  # no old name is silently dropped by rclpy
    assert TABLE['discount'].default == 0.99 and TABLE['reward_scale'].default == 0.01
    assert TABLE['gate.episodes'].default == 5 and TABLE['gate.episodes'].bounds == (1, 1000)
    assert TABLE['value_coefficient'].description == ' '.join(
        field_docs(A2CConfig)['value_coefficient'].split())
    assert TABLE['goal_reward'].description.startswith('Added to ``r_t`` on the step')
    for name, parameter in TABLE.items():
        assert parameter.description, name
        assert (parameter.bounds is None) == isinstance(parameter.default, (str, bool)), name
        if name in A2C_RANGES:
            assert parameter.bounds == A2C_RANGES[name]


def test_the_shipped_params_file_is_every_parameter_at_its_default():
    values = read_params_file(LEARNER_YAML, 'learner_node')
    assert set(values) == set(TABLE)
    differing = {name: (value, TABLE[name].default) for name, value in values.items()
                 if value != TABLE[name].default or type(value) is not type(TABLE[name].default)}
    assert differing == {}
    assert build_settings(values, str(LEARNER_YAML), SETTINGS) == [LearnerNodeSettings(),
                                                                   LearnerConfig()]


def test_values_build_nested_settings_and_keep_what_is_not_a_parameter():
    settings, config = build_settings(
        {'discount': 0.9, 'reward_scale': 1, 'rollout_steps': 12, 'gate.episodes': 2,
         'torch_threads': 2}, 'test', SETTINGS)
    assert settings == LearnerNodeSettings(torch_threads=2)
    assert config.a2c == replace(LearnerConfig().a2c, rollout_steps=12, discount=0.9,
                                 reward_scale=1.0)
    assert config.gate == GateConfig(episodes=2) and config.goal_reward == 500.0
    assert isinstance(config.a2c.reward_scale, float)


@pytest.mark.parametrize('values, message', [
    ({'gamma': 0.9}, "test: unknown parameters ['gamma']"),
    ({'imitation_weight': 1.0}, "unknown parameters ['imitation_weight']"),
    ({'gate.episodes': 0}, 'gate.episodes must be in [1, 1000], got 0'),
    ({'gate.episodes': 2.0}, 'gate.episodes must be of type int, got 2.0'),
    ({'discount': True}, 'discount must be of type float, got True'),
    ({'discount': float('nan')}, 'discount must be in [0.01, 1.0], got nan'),
    ({'publish_best_on_exit': 'yes'}, 'publish_best_on_exit must be of type bool'),
])
def test_unknown_names_wrong_types_and_out_of_range_values_are_refused(values, message):
    with pytest.raises(LearningError, match='^test: ') as error:
        build_settings(values, 'test', SETTINGS)
    assert message in str(error.value)


def test_a_params_file_is_read_as_rcl_reads_it(tmp_path):
    path = tmp_path / 'params.yaml'
    path.write_text(yaml.safe_dump({
        '/robot/learner_node': {'ros__parameters': {'gate': {'episodes': 3}, 'discount': 0.9}},
        '/**': {'ros__parameters': {'discount': 0.5, 'end_grace': 1.0}},
        'policy_node': {'ros__parameters': {'control_rate': 10.0}}}))
    assert read_params_file(path, 'learner_node') == {'gate.episodes': 3, 'discount': 0.9,
                                                      'end_grace': 1.0}
    assert read_params_file(path, 'goal_checker') == {'discount': 0.5, 'end_grace': 1.0}
    path.write_text('policy_node: {ros__parameters: {control_rate: 10.0}}\n')
    with pytest.raises(LearningError, match='sets no ros__parameters for learner_node'):
        read_params_file(path, 'learner_node')
    path.write_text('learner_node: {ros__parameters: [1, 2]}\n')
    with pytest.raises(LearningError, match='learner_node holds no ros__parameters mapping'):
        read_params_file(path, 'learner_node')
    path.write_text('learner_node: {ros__parameters: {discount: [0.9\n')
    with pytest.raises(LearningError, match='is not valid YAML'):
        read_params_file(path, 'learner_node')
    with pytest.raises(LearningError, match='cannot read'):
        read_params_file(tmp_path / 'missing.yaml', 'learner_node')


class Declared:
    """What ``rclpy.Node.declare_parameter`` returns: the override, else the default."""

    def __init__(self, value):
        self.value = value


class FakeNode:
    """Records declarations; ``overrides`` play the command line's ``-p NAME:=VALUE``."""

    def __init__(self, overrides):
        self.overrides, self.declared = overrides, {}

    def get_name(self):
        return 'learner_node'

    def declare_parameter(self, name, default, descriptor: ParameterDescriptor):
        self.declared[name] = (default, descriptor)
        return Declared(self.overrides.get(name, default))


def test_the_node_declares_every_parameter_with_its_description_and_range():
    node = FakeNode({'value_coefficient': 0.25, 'gate.success_margin': 0.5})
    settings, config = declare_settings(node)
    assert set(node.declared) == set(TABLE)
    assert config.a2c.value_coefficient == 0.25 and config.gate.success_margin == 0.5
    assert settings == LearnerNodeSettings()
    default, descriptor = node.declared['rollout_steps']
    assert default == 30 and descriptor.description == TABLE['rollout_steps'].description
    assert [(r.from_value, r.to_value, r.step) for r in descriptor.integer_range] == [(1, 1000, 1)]
    default, descriptor = node.declared['discount']
    assert default == 0.99 and not descriptor.integer_range
    assert [(r.from_value, r.to_value) for r in descriptor.floating_point_range] == [(0.01, 1.0)]
    _, descriptor = node.declared['output_dir']
    assert not descriptor.integer_range and not descriptor.floating_point_range


def test_learn_bag_refuses_a_bad_config_in_one_line(tmp_path, capsys):
    path = tmp_path / 'learner.yaml'
    path.write_text('learner_node:\n  ros__parameters:\n    discount: 2.0\n')
    assert bag_main([str(tmp_path / 'bag'), '--config', str(path), '--output-dir',
                     str(tmp_path / 'out')]) == 2
    lines = capsys.readouterr().err.splitlines()
    assert lines == [f'macn_learn_bag: {path}: discount must be in [0.01, 1.0], got 2.0']
    assert bag_main([str(tmp_path / 'bag'), '--config', str(LEARNER_YAML), '--gate-episodes',
                     '0', '--output-dir', str(tmp_path / 'out')]) == 2
    assert capsys.readouterr().err.startswith(f'macn_learn_bag: {LEARNER_YAML} with the flags: '
                                              'gate.episodes must be in [1, 1000]')
    assert not (tmp_path / 'out').exists()


@pytest.mark.parametrize('text, expected', [
    ('clip_to_behaviour:=true', ('clip_to_behaviour', True)), ('epochs:=4', ('epochs', 4)),
    ('gate.return_margin:=0.5', ('gate.return_margin', 0.5)),
    ('output_dir:=runs/x', ('output_dir', 'runs/x'))])
def test_an_override_is_a_name_and_one_yaml_scalar(text, expected):
    assert parse_assignment(text) == expected


@pytest.mark.parametrize('text', ['epochs=4', ':=4', 'epochs:=', 'epochs:=[4]',
                                  'epochs:={a: 1}', 'epochs:="unclosed'])
def test_a_malformed_override_is_refused(text):
    with pytest.raises(LearningError, match='is not NAME:=VALUE'):
        parse_assignment(text)


def test_learn_bag_overrides_are_checked_like_the_params_file(tmp_path, capsys):
    out = tmp_path / 'out'
    assert bag_main([str(tmp_path / 'bag'), '--config', str(LEARNER_YAML), '-p', 'epochs:=0',
                     '--output-dir', str(out)]) == 2
    assert capsys.readouterr().err.splitlines() == [
        f'macn_learn_bag: {LEARNER_YAML} with the flags: epochs must be in [1, 100], got 0']
    assert bag_main([str(tmp_path / 'bag'), '-p', 'epochs', '--output-dir', str(out)]) == 2
    assert "'epochs' is not NAME:=VALUE" in capsys.readouterr().err
    assert not out.exists()
