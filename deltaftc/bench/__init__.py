"""The benchmark behind `deltaftc bench`: one module per measurement family (closed loop,
recording and render, throughput), timers, and the suite that assembles and prints them."""
