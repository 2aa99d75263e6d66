"""Packing: the tray model, rasterisation, the feasibility engine, strategies and the planner."""

from traypack.pack.hand import HSR, Hand, parse_hand
from traypack.pack.planner import plan_objects
from traypack.pack.settings import PackSettings
from traypack.pack.tray import Tray, parse_tray_size

__all__ = ["HSR", "Hand", "PackSettings", "Tray", "parse_hand", "parse_tray_size", "plan_objects"]
