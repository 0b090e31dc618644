"""The data at rest: the store and its schema, the tick layout, the trial state machine.

Imports only the standard library, numpy and core/ (tests/test_layers.py checks it): the
studies and the server read and write through this package, never the other way round.
"""
