"""The default online method (``--online``): causal, every frame decided from the past only (what a live
preview needs). :mod:`.tracking` is the pass (traces riding tracklets, events, gates, the one-to-one
assignment); :mod:`.frame_geometry` what it knows about its free traces at some frames of a block."""
