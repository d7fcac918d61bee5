"""The episode loop around the MuJoCo plant, in two engines (Python and compiled), and batches of episodes.

Modules, each importing only those above it:
    stages       the stages of a control period both engines run (jitable), the divergence reasons
    setup        `Episode` (the live objects of one episode) and `LoopOutcome`
    python_loop  the Python engine
    cache        the compiled code's on-disk cache, keyed by the compiled sources' content
    kernel       the compiled engine (one numba kernel per controller law and observer)
    episode      `run_episode`: builds the episode, picks the engine, returns the `EpisodeResult`
    batch        many compiled episodes on threads
    forked       the controllers of one study in a few forked processes (`deltaftc run`)
    progress     the one progress display of a run
"""
