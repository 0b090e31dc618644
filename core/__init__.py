"""Pure numerics of skill-level-based hybrid shared control (Byeon, Sun, Hwang).

Sans-I/O: nothing here reads a clock, touches a socket or a file, or uses global
random state. Randomness enters only through a passed ``numpy.random.Generator``.
"""
