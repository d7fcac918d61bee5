"""Looking at episodes: figures (`figures`), the report (`report`), rerun recordings
(`recording`) and offscreen videos (`video`), in one palette (`style`).

The viewers read episodes (`deltaftc.record`) and their analysis (`deltaftc.analysis`: metrics
and their catalogue, the fault timeline, the sensor story); they never run one.
"""
