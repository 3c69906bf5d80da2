"""Importers: networks from other tools turned into lvmg-design specs."""
