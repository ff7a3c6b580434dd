"""VacuumBot: a side-view cart with a telescoping arm that must touch a dust particle (SPEC §3.1)."""

from robots.vacuumbot.model import VacuumBot, VacuumBotParameters

__all__ = ["VacuumBot", "VacuumBotParameters"]
