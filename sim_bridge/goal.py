"""
Goal regions moved to :mod:`macn_nav.goal`; these names stay for their last importers here.

``sim_bridge.episodes`` (``inside``), ``sim_bridge.render`` (``CircleRegion``) and
``macn_nav.bringup`` (``region_to_dict``) still import them from here; new code imports
:mod:`macn_nav.goal`.
"""

from macn_nav.goal import CircleRegion, inside, region_to_dict

__all__ = ['CircleRegion', 'inside', 'region_to_dict']
