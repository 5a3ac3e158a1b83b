"""The benchmark cases: validation data (:mod:`.data`), error metrics (:mod:`.metrics`), plots
(:mod:`.plots`), the ``validate`` comparisons (:mod:`.validate`) and parameter sweeps
(:mod:`.sweep`)."""
