"""
The two loops of the robot's batch-1 step, compiled (numba): value iteration and the DNC memory.

:class:`macn_nav.model.numpy_step.NumpyStep` runs the model's step for one sequence. In numpy
its VI backups and the DNC's memory equations are ~130 calls on arrays of 64-100 elements, each
mostly call overhead; here each is one compiled call over plain loops (``cache=True``: compiled
once per machine and source, then loaded in a fraction of a second; ``make setup`` compiles
them). The arithmetic is the model's, in float32 like the eager model's:

* :func:`value_iteration`: paper §III.A, eq. (15), ``V_0 = 0``,
  ``Q_k[a, s] = R_bar[s] + sum_{s'} gamma f(s' | s, a) V_{k-1}[s']`` over the ``3 x 3``
  neighbourhood of ``s`` (zero outside the grid), ``V_k = max_a Q_k``,
* :func:`memory_step`: :mod:`macn_nav.model.memory`'s equations for one sequence, in its order
  (retention and usage, write content and allocation, write weights, memory, link,
  precedence, read weights of the three modes, read vectors).

Every array is float32 and C-contiguous; shapes as in :class:`macn_nav.model.memory.MemoryState`
without the batch dimension (``N`` slots, ``W`` words, ``R`` read heads). The first call in a
process loads the compiled code from numba's cache (~0.3 s here) or, the first time on a machine
or after the source changed, compiles it (~8 s); :func:`compile_kernels` does that ahead
(``make setup`` runs it).
"""

from macn_nav.model.state import NORM_FLOOR, READ_MODES, USAGE_FLOOR
from numba import njit
import numpy as np

SOFTPLUS_LINEAR_ABOVE = 20.0
"""``softplus(x) = x`` above this, as torch's ``threshold`` (its default, 20)."""


@njit(cache=True)
def value_iteration(kernel, reward, iterations, pool, values, padded):
    """
    ``V_K`` of eq. (15) into ``values`` ``(H, W)``; returns its ``pool x pool`` maxima, flat.

    :param kernel: ``gamma f(. | s, a)``, ``(A, 9)`` in ``(dy, dx)`` row order.
    :param reward: ``R_bar``, ``(H, W)``.
    :param iterations: ``K``.
    :param pool: side of the max-pooling windows (rows and columns past a whole window are
        left out, as ``max_pool2d`` does).
    :param padded: ``(H + 2, W + 2)`` scratch: ``V_{k-1}`` inside a zero border.
    :returns: ``(H // pool * (W // pool),)`` in row-major window order.
    """
    actions = kernel.shape[0]
    rows, columns = reward.shape
    padded[:, :] = 0.0
    for _ in range(iterations):
        for y in range(rows):
            for x in range(columns):
                best = -np.inf
                for action in range(actions):
                    total = np.float32(0.0)
                    for dy in range(3):
                        for dx in range(3):
                            total += kernel[action, dy * 3 + dx] * padded[y + dy, x + dx]
                    total += reward[y, x]
                    best = max(best, total)
                values[y, x] = best
        padded[1:-1, 1:-1] = values
    pooled_rows, pooled_columns = rows // pool, columns // pool
    pooled = np.empty(pooled_rows * pooled_columns, np.float32)
    for row in range(pooled_rows):
        for column in range(pooled_columns):
            pooled[row * pooled_columns + column] = values[
                row * pool:(row + 1) * pool, column * pool:(column + 1) * pool].max()
    return pooled


@njit(cache=True)
def _content_weights(memory, key, strength, out):
    """``C(M, k, beta)[j] = softmax_j(beta cos(M[j], k))`` into ``out`` ``(N,)``."""
    slots, words = memory.shape
    key_norm = np.float32(0.0)
    for word in range(words):
        key_norm += key[word] * key[word]
    key_norm = np.float32(np.sqrt(key_norm)) + np.float32(NORM_FLOOR)
    top = -np.inf
    for slot in range(slots):
        slot_norm = np.float32(0.0)
        for word in range(words):
            slot_norm += memory[slot, word] * memory[slot, word]
        slot_norm = np.float32(np.sqrt(slot_norm)) + np.float32(NORM_FLOOR)
        cosine = np.float32(0.0)
        for word in range(words):
            cosine += (key[word] / key_norm) * (memory[slot, word] / slot_norm)
        out[slot] = cosine * strength
        top = max(top, out[slot])
    total = np.float32(0.0)
    for slot in range(slots):
        out[slot] = np.exp(out[slot] - top)
        total += out[slot]
    for slot in range(slots):
        out[slot] /= total


@njit(cache=True)
def _squash(raw, heads, words):
    """Split and squash the controller's flat interface as ``memory.parse_interface``."""
    one = np.float32(1.0)
    keys = heads * words + 2 * words
    strengths = np.empty(heads + 1, np.float32)  # 1 + softplus, linear above 20 as torch's
    for index in range(heads + 1):
        value = raw[keys + index]
        strengths[index] = one + (value if value > SOFTPLUS_LINEAR_ABOVE
                                  else np.log1p(np.exp(value)))
    start = keys + heads + 1
    gates = np.empty(words + heads + 2, np.float32)
    for index in range(words + heads + 2):
        gates[index] = one / (one + np.exp(-raw[start + index]))
    start += words + heads + 2
    modes = np.empty((heads, READ_MODES), np.float32)
    for head in range(heads):
        logits = raw[start + head * READ_MODES:start + (head + 1) * READ_MODES]
        exponentials = np.exp(logits - logits.max())
        modes[head] = exponentials / exponentials.sum()
    return (raw[:heads * words].reshape((heads, words)), strengths[:heads],
            raw[heads * words:heads * words + words], strengths[heads],
            raw[heads * words + words:keys], gates[:words], gates[words:words + heads],
            gates[words + heads], gates[words + heads + 1], modes)


@njit(cache=True)
def memory_step(memory, usage, link, precedence, write_weights, read_weights, interface):
    """
    One step of the DNC memory; returns the next ``MemoryState`` fields, in its order.

    State in: ``M (N, W)``, ``u (N,)``, ``L (N, N)``, ``p (N,)``, ``w^w (N,)``, ``w^r (R, N)``;
    ``interface``: the controller's raw interface vector, laid out as
    :func:`macn_nav.model.memory.parse_interface` reads it.
    """
    slots, words = memory.shape
    heads = read_weights.shape[0]
    (read_keys, read_strengths, write_key, write_strength, write_vector, erase, free_gates,
     allocation_gate, write_gate, read_modes) = _squash(interface, heads, words)
    one, floor = np.float32(1.0), np.float32(USAGE_FLOOR)
    next_usage = np.empty(slots, np.float32)
    floored = np.empty(slots, np.float32)
    for slot in range(slots):
        retention = one
        for head in range(heads):
            retention *= one - free_gates[head] * read_weights[head, slot]
        next_usage[slot] = (usage[slot] + write_weights[slot]
                            - usage[slot] * write_weights[slot]) * retention
        floored[slot] = floor + (one - floor) * next_usage[slot]
    write_content = np.empty(slots, np.float32)
    _content_weights(memory, write_key, write_strength, write_content)
    # Allocation over the slots by increasing usage; ties to the lower index (stable sort).
    allocation = np.empty(slots, np.float32)
    free_product = one
    for slot in np.argsort(floored, kind='mergesort'):
        allocation[slot] = (one - floored[slot]) * free_product
        free_product *= floored[slot]
    next_write = np.empty(slots, np.float32)
    written = np.float32(0.0)
    for slot in range(slots):
        next_write[slot] = write_gate * (allocation_gate * allocation[slot]
                                         + (one - allocation_gate) * write_content[slot])
        written += next_write[slot]
    next_memory = np.empty_like(memory)
    next_link = np.empty_like(link)
    next_precedence = np.empty(slots, np.float32)
    for i in range(slots):
        for word in range(words):
            next_memory[i, word] = (memory[i, word] * (one - next_write[i] * erase[word])
                                    + next_write[i] * write_vector[word])
        for j in range(slots):
            linked = ((one - next_write[i] - next_write[j]) * link[i, j]
                      + next_write[i] * precedence[j])
            next_link[i, j] = linked * 0.0 if i == j else linked  # 0, or NaN from NaN
        next_precedence[i] = (one - written) * precedence[i] + next_write[i]
    next_read = np.empty_like(read_weights)
    read_content = np.empty(slots, np.float32)
    read_vectors = np.zeros((heads, words), np.float32)
    for head in range(heads):
        _content_weights(next_memory, read_keys[head], read_strengths[head], read_content)
        for j in range(slots):
            backward = np.float32(0.0)  # (w^r L)[j]
            forward = np.float32(0.0)   # (L w^r)[j]
            for i in range(slots):
                backward += read_weights[head, i] * next_link[i, j]
                forward += read_weights[head, i] * next_link[j, i]
            next_read[head, j] = (read_modes[head, 0] * backward
                                  + read_modes[head, 1] * read_content[j]
                                  + read_modes[head, 2] * forward)
            for word in range(words):
                read_vectors[head, word] += next_read[head, j] * next_memory[j, word]
    return (next_memory, next_usage, next_link, next_precedence, next_write, next_read,
            read_vectors)


def compile_kernels():
    """Compile (or load from the cache) both kernels for the arrays the numpy step passes."""
    value_iteration(np.zeros((1, 9), np.float32), np.zeros((2, 2), np.float32), 1, 2,
                    np.zeros((2, 2), np.float32), np.zeros((4, 4), np.float32))
    square, vector = np.zeros((2, 2), np.float32), np.zeros(2, np.float32)
    # One head, one word, two slots: an interface of 3 + 2 + 4 + 3 numbers.
    memory_step(np.zeros((2, 1), np.float32), vector, square, vector, vector,
                np.zeros((1, 2), np.float32), np.zeros(12, np.float32))
