"""Local tooling the tests and the benches share (never imported by the platform itself).

:mod:`~server.devtools.loopback`: a free loopback port, the real app served in a thread or as a
subprocess, which process holds a connection; :mod:`~server.devtools.pgcluster`: a throwaway
PostgreSQL cluster; :mod:`~server.devtools.chromium`: Debian's Chromium and its flags.
"""
