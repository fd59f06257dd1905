"""The generators of benches/tables.py, a module per group of results; common.py holds the result
files' reader and the formatting they share. benches/tables.py imports them and names each
block's generator in BLOCKS."""
