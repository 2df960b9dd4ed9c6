"""Live view at camera rate: frame sources that never hang (:mod:`.source`), tracking and pose per
frame (:mod:`.process`), labelled recording into a session (:mod:`.record`). docs/live.md."""
