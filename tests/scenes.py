"""Small scenes shared by several test modules (one place, so they share compilations too)."""

# a 0.4 x 0.4 tank, 0.2 m of water, l0 = 0.04: a few hundred particles, fast to compile and run
SMALL_TANK = """
dim = 2
l0 = 0.04
[tank]
length = 0.4
height = 0.4
fill_depth = 0.2
[solver]
dt = 1e-3
"""
