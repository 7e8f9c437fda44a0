"""Independent peers of bxopt, outside the installed package (they need scipy, a test and
benchmark dependency): ``reference`` (the numpy joint-angle model, Kane's method, the
thesis's RK5) and ``peer_hybrid`` (the plain-numpy hybrid Table 4-2 run). Used by the tests,
the benchmark and the thesis chapter-3 study."""
