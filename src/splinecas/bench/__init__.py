"""Benchmarks: splinecas against CasADi/IPOPT and python-control, and how it scales.

- :mod:`splinecas.bench.problems`: the replan problems (scenario initial states and closed-loop
  replans) and the identical scoring of every method's trajectory;
- :mod:`splinecas.bench.peers`: the CasADi/IPOPT and python-control formulations;
- :mod:`splinecas.bench.run`: the ``splinecas bench`` subcommand (``add_parser``, ``run``).

CasADi and python-control are the optional extra ``splinecas[bench]``; they are imported only
when a peer is built.
"""
