"""Declared, range-checked ROS parameters shared by the nodes."""

import math

from macn_nav.scan import MAX_INVALID_SHARE, MAX_TOO_CLOSE_SHARE, ScanLimits, ScanSpec
from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor
from rcl_interfaces.msg import SetParametersResult


def ranged_descriptor(description, low, high, integer: bool) -> ParameterDescriptor:
    """Describe a parameter limited to ``[low, high]``: an integer range or a double range."""
    if integer:
        return ParameterDescriptor(
            description=description,
            integer_range=[IntegerRange(from_value=int(low), to_value=int(high), step=1)])
    return ParameterDescriptor(
        description=description,
        floating_point_range=[FloatingPointRange(from_value=float(low), to_value=float(high))])


def declare_float(node, name, default, low, high, description):
    """Declare a double parameter limited to ``[low, high]``; returns its value."""
    descriptor = ranged_descriptor(description, low, high, integer=False)
    return node.declare_parameter(name, float(default), descriptor).value


def declare_int(node, name, default, low, high, description):
    """Declare an integer parameter limited to ``[low, high]``; returns its value."""
    descriptor = ranged_descriptor(description, low, high, integer=True)
    return node.declare_parameter(name, int(default), descriptor).value


def declare_text(node, name, default, description, choices=None):
    """Declare a string parameter; with ``choices``, refuse any other value at start-up."""
    value = node.declare_parameter(name, str(default),
                                   ParameterDescriptor(description=description)).value
    if choices is not None and value not in choices:
        raise ValueError(f'parameter {name} must be one of {list(choices)}, got {value!r}')
    return value


def declare_bool(node, name, default, description):
    """Declare a boolean parameter; returns its value."""
    return node.declare_parameter(name, bool(default),
                                  ParameterDescriptor(description=description)).value


def declare_scan_spec(node, default: ScanSpec = ScanSpec()) -> ScanSpec:
    """Declare ``scan.*`` parameters describing what the model expects; returns the spec."""
    return ScanSpec(
        beams=declare_int(node, 'scan.beams', default.beams, 10, 4096,
                          'Number of model input beams the scan is resampled to'),
        fov=declare_float(node, 'scan.fov', default.fov, 0.1, 2 * math.pi,
                          'Model field of view in radians, centred straight ahead'),
        range_min=declare_float(node, 'scan.range_min', default.range_min, 0.0, 10.0,
                                'Shortest range in metres the model input distinguishes'),
        range_max=declare_float(node, 'scan.range_max', default.range_max, 0.1, 100.0,
                                'Range in metres that normalises to 1.0 (no return)'),
    )


def declare_scan_limits(node) -> ScanLimits:
    """Declare ``scan.max_invalid_share`` and ``scan.max_too_close_share``; returns the limits."""
    return ScanLimits(
        max_invalid_share=declare_float(
            node, 'scan.max_invalid_share', MAX_INVALID_SHARE, 0.0, 1.0,
            'Largest share of the readings inside the model field of view that may be invalid '
            '(NaN or negative) before a scan is refused as blind. Default 0.5: real Hokuyo and '
            'SICK logs show at most 13.7 %, even counting Hokuyo error codes as invalid '
            '(macn_nav.scan)'),
        max_too_close_share=declare_float(
            node, 'scan.max_too_close_share', MAX_TOO_CLOSE_SHARE, 0.0, 1.0,
            'Largest share of the readings inside the model field of view that may be too close '
            '(below range_min or -inf) before a scan is refused as blind (a covered window, a '
            'driver reporting every reading as 0). Default 0.5: real SICK logs show none, a '
            'Hokuyo URG passing its errors through as 0 at most 13.7 % (macn_nav.scan)'),
    )


def start_up_only(parameters) -> SetParametersResult:
    """``on_set_parameters`` guard of a node that reads its parameters once: refuse changes."""
    names = sorted(parameter.name for parameter in parameters)
    return SetParametersResult(successful=False, reason=f'{names} can only be set at start-up')


def reject_non_finite(parameters) -> SetParametersResult:
    """``on_set_parameters`` guard: refuse NaN and infinities, which ranges let through."""
    for parameter in parameters:
        value = parameter.value
        if isinstance(value, float) and not math.isfinite(value):
            return SetParametersResult(successful=False,
                                       reason=f'{parameter.name} must be finite, got {value}')
    return SetParametersResult(successful=True)
