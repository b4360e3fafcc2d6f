"""Lookup-table DP (the paper): offline tables over wheel power x speed x battery-energy change
(tables, table_cache), online the shortest path over the battery-energy lattice (lattice) planned by
LookupDP (solver)."""
