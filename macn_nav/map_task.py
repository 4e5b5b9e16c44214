"""A map world's task: the ``start`` and ``goal`` that ``sim_bridge.worlds.get_world`` takes."""


def world_options(source) -> dict:
    """Return the map-world options (``start``, ``goal``) that ``source`` (flags, preset) sets."""
    return {key: getattr(source, key) for key in ('start', 'goal')
            if getattr(source, key, None) is not None}
