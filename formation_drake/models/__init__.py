"""Robot models shipped as package data (SDFormat templates) and their renderers."""
