"""
The inference step of :meth:`MACNPolicy.act` as a TorchScript trace, one per batch size.

``act`` is called once per vector step in rollout collection (batch ``B``) and once per step
of an evaluation (batch 1; the robot's node decides through :mod:`macn_nav.model.numpy_step`,
equal to 1e-6); its forward pass is about 150 small ops whose Python dispatch
costs as much as their arithmetic. Traced, the same aten ops run from TorchScript's interpreter
without the Python frames in between: the outputs are bit-for-bit those of the eager step
(:mod:`test.test_model_traced`), at roughly half the wall time at batch 1.

One step, for scans ``(B, beams)`` and the recurrent state flattened to its tensors::

    perceive -> core step (no reset: ``act`` applies episode starts before) -> heads
             -> (pi(. | s_t) (B, A), V(s_t) (B,), *next state tensors)

A trace records shapes where the model passes them as Python numbers (the VI's grouped
convolution takes ``groups = B``), so each batch size gets its own trace, made on first use.
The trace holds the policy's parameters by reference, so optimizer steps and
``load_state_dict`` are seen by it; the cache lives beside the policy (not in it), so a
``state_dict`` or a deep copy carries no traced module.
"""

import threading
from typing import Dict, Tuple
import warnings
import weakref

import torch
from torch import nn
from torch.nn import functional

_CACHE: 'weakref.WeakKeyDictionary[nn.Module, Dict[int, torch.jit.ScriptModule]]' = (
    weakref.WeakKeyDictionary())
_LOCK = threading.Lock()


def flatten_state(state) -> Tuple[torch.Tensor, ...]:
    """Return the tensors of a (nested) NamedTuple state, depth first."""
    if isinstance(state, torch.Tensor):
        return (state,)
    return tuple(tensor for field in state for tensor in flatten_state(field))


def unflatten_state(template, tensors):
    """Rebuild a state shaped like ``template`` from :func:`flatten_state`'s ``tensors``."""
    tensors = iter(tensors)

    def rebuild(node):
        if isinstance(node, torch.Tensor):
            return next(tensors)
        return type(node)(*(rebuild(field) for field in node))

    return rebuild(template)


class _InferenceStep(nn.Module):
    """The eager step that is traced: :meth:`MACNPolicy.act` between reset and sampling."""

    def __init__(self, policy: nn.Module, template):
        super().__init__()
        self.policy = policy
        self.template = template

    def forward(self, scans: torch.Tensor, *state: torch.Tensor):
        _, inputs = self.policy.perceive(scans)
        output, next_state = self.policy._core_step(
            inputs, unflatten_state(self.template, state), None)
        logits, values = self.policy._heads(output)
        return (functional.softmax(logits, dim=-1), values) + flatten_state(next_state)


def eager_step(policy: nn.Module, scans: torch.Tensor, state):
    """``(pi (B, A), V (B,), next state)`` computed eagerly (the reference of the trace)."""
    outputs = _InferenceStep(policy, state)(scans, *flatten_state(state))
    return outputs[0], outputs[1], unflatten_state(state, outputs[2:])


def traced_step(policy: nn.Module, scans: torch.Tensor, state):
    """``(pi (B, A), V (B,), next state)`` from the trace for this batch size (made if new)."""
    batch = scans.shape[0]
    with _LOCK:
        traces = _CACHE.setdefault(policy, {})
        trace = traces.get(batch)
        if trace is None:
            trace = traces[batch] = _trace(policy, scans, state)
    outputs = trace(scans, *flatten_state(state))
    return outputs[0], outputs[1], unflatten_state(state, outputs[2:])


def _trace(policy: nn.Module, scans: torch.Tensor, state) -> torch.jit.ScriptModule:
    # Outside inference mode (a trace cannot record inference tensors) and without autograd;
    # example inputs are fresh copies so that the caller's tensors are not captured.
    with torch.inference_mode(False), torch.no_grad(), warnings.catch_warnings():
        warnings.simplefilter('ignore')
        example = tuple(tensor.clone() for tensor in (scans, *flatten_state(state)))
        return torch.jit.trace(_InferenceStep(policy, state), example, check_trace=False)
