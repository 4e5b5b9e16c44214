"""Model configuration and the four variants of the paper (§IV: AC, AC+AR, MA+AC, MA+AC+AR)."""

from dataclasses import asdict, dataclass, fields
import enum

from macn_nav.scan import ScanSpec


class ModelError(ValueError):
    """A model configuration, variant, input or recurrent state that cannot be used."""


CRITICS = ('shared', 'separate')
"""Values of :attr:`ModelConfig.critic`."""

ADDED_KEYS = {'critic': 'shared'}
"""Keys added after checkpoints were first shipped, with the value that older ones had."""


MAX_MEMORY_SLOTS = 2048
"""
The most :attr:`ModelConfig.memory_slots` a config may name (the paper's memory has 64).

The DNC's temporal link matrix holds ``N x N`` floats per batch element and sizes no parameter,
so a checkpoint's metadata alone could otherwise ask for any amount of memory: 2048 slots is
16 MiB per element, 100,000 would be 40 GB.
"""


class Variant(str, enum.Enum):
    """Which parts of MACN a policy has; the value is the command-line flag."""

    AC = 'ac'
    AC_AR = 'ac_ar'
    MA_AC = 'ma_ac'
    MA_AC_AR = 'ma_ac_ar'

    @property
    def memory(self) -> bool:
        """Whether the core is the DNC (paper MA); otherwise a plain LSTM (paper §IV.B)."""
        return self in (Variant.MA_AC, Variant.MA_AC_AR)

    @property
    def auxiliary(self) -> bool:
        """Whether the SP, RP and AP heads and their pseudo-rewards are present (paper AR)."""
        return self in (Variant.AC_AR, Variant.MA_AC_AR)

    @classmethod
    def parse(cls, value) -> 'Variant':
        """Variant from its flag (``'ma_ac_ar'``) or itself; anything else raises ModelError."""
        try:
            return cls(value)
        except ValueError:
            raise ModelError(f'unknown variant {value!r}; choose one of '
                             f'{[variant.value for variant in cls]}') from None


@dataclass(frozen=True)
class ModelConfig:
    """
    Sizes of every part of the MACN policy; saved in every checkpoint.

    Defaults follow the paper where it gives a number (§IV.A: 100 beams as 10 x 10, memory 64
    slots x word 8); the rest are chosen for a 10 x 10 local grid and a 1 ms forward pass.
    """

    beams: int = ScanSpec().beams
    """Input beams per scan, ``ScanSpec.beams`` (paper: 100)."""

    grid_rows: int = 10
    """Rows ``m`` of the ``m x n`` reshape of the scan fed to the encoder (paper: 10 x 10)."""

    encoder_channels: int = 16
    """Channels of the encoder's two 3x3 convolutions over the reshaped scan."""

    feature_size: int = 64
    """Size of the shared encoding ``phi(s_t)`` used by actor-critic and auxiliary heads."""

    vi_iterations: int = 10
    """
    ``K``, value-iteration steps of the VI module (paper §III.A, after VIN).

    Each step is the backup ``V_{k+1}(s) = max_a [R(s, a) + gamma sum_{s'} f(s' | s, a) V_k(s')]``
    of paper §III.A, eq. (15).
    """

    vi_actions: int = 8
    """Channels of the VI Q map: the actions ``a`` of the local MDP ``M_t`` (§III.A, eq. (15))."""

    vi_discount: float = 0.95
    """
    Discount ``gamma`` inside the VI module; the learned kernel ``f`` is normalised.

    The ``gamma`` of ``R(s, a) + gamma sum_{s'} f(s' | s, a) V_k(s')`` in paper §III.A, eq. (15);
    the paper gives no value for it (§IV: VI settings as in MACN).
    """

    value_pool: int = 2
    """Max-pool window that subsamples the value map to the local value map (paper §IV.A)."""

    controller_size: int = 128
    """Hidden units of the LSTM: the DNC controller, or the core of non-memory variants."""

    memory_slots: int = 64
    """``N``, rows of the DNC external memory ``M`` (paper §IV.A: 64)."""

    word_size: int = 8
    """``W``, width of one memory word (paper §IV.A: 8)."""

    read_heads: int = 2
    """``R``, DNC read heads ``w^{r,i}``."""

    dense_size: int = 128
    """Width of the dense layer between the core output and the actor / critic heads."""

    auxiliary_size: int = 128
    """Hidden width of each auxiliary network (``theta_SP``, ``theta_RP``, ``theta_AP``)."""

    critic: str = 'shared'
    """
    What the critic ``V`` reads. ``'shared'``, the paper's Fig. 3: actor and critic are two
    linear heads on one dense layer over the core output, so the value loss trains the encoder,
    VI module and core as much as the policy loss does. ``'separate'`` (not in the paper): the
    critic has its own dense layer over a stop-gradient copy of the core output, so the value
    regression no longer moves the features the actor reads (as SB3's separate policy and value
    networks); the encoder, VI module and core learn from the policy and auxiliary losses.
    """

    def __post_init__(self):
        for field in fields(self):
            value = getattr(self, field.name)
            if field.type is int or field.type == 'int':
                if isinstance(value, bool) or not isinstance(value, int) or value < 1:
                    raise ModelError(f'ModelConfig.{field.name} must be a positive integer, '
                                     f'got {value!r}')
        if not (isinstance(self.vi_discount, (int, float)) and 0.0 < self.vi_discount <= 1.0):
            raise ModelError('ModelConfig.vi_discount must be in (0, 1], got '
                             f'{self.vi_discount!r}')
        if self.critic not in CRITICS:
            raise ModelError(f'ModelConfig.critic must be one of {list(CRITICS)}, got '
                             f'{self.critic!r}')
        if self.memory_slots > MAX_MEMORY_SLOTS:
            raise ModelError(f'ModelConfig.memory_slots {self.memory_slots} is more than '
                             f'{MAX_MEMORY_SLOTS} (its N x N link matrix alone would take '
                             f'{4 * self.memory_slots ** 2 >> 20} MiB per batch element)')
        if self.beams % self.grid_rows:
            raise ModelError(f'{self.beams} beams cannot be reshaped into {self.grid_rows} rows')
        if min(self.grid_rows, self.grid_columns) < self.value_pool:
            raise ModelError(f'value_pool {self.value_pool} is larger than the '
                             f'{self.grid_rows} x {self.grid_columns} grid')

    @property
    def grid_columns(self) -> int:
        """Columns ``n`` of the reshaped scan."""
        return self.beams // self.grid_rows

    @property
    def local_value_size(self) -> int:
        """Count entries of the max-pooled local value map."""
        return (self.grid_rows // self.value_pool) * (self.grid_columns // self.value_pool)

    def to_dict(self) -> dict:
        """Plain-JSON form, for checkpoint metadata."""
        return asdict(self)

    @classmethod
    def from_dict(cls, data) -> 'ModelConfig':
        """
        Inverse of :meth:`to_dict`; unknown or missing keys raise :class:`ModelError`.

        A key of :data:`ADDED_KEYS` may be missing (a checkpoint older than it) and then takes
        the value those checkpoints had.
        """
        expected = {field.name for field in fields(cls)}
        if isinstance(data, dict):
            data = {**ADDED_KEYS, **data}
        if not isinstance(data, dict) or set(data) != expected:
            raise ModelError(f'model config must have exactly the keys {sorted(expected)}, '
                             f'got {data!r}')
        return cls(**data)
