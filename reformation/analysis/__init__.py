"""Questions asked of a recording: metrics (pure), reports, figures, Foxglove channels.

``analyze(recording) -> Report`` lives in :mod:`reformation.analysis.report`.
"""
