"""Cassie, the biped: a reduced-order pelvis model optimised by CasADi/IPOPT collocation (SPEC §3.2)."""

from robots.cassie.model import Cassie, CassieParameters

__all__ = ["Cassie", "CassieParameters"]
