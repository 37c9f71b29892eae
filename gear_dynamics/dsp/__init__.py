"""Signal processing shared by the real-time core and the offline tools: order tracking.

``orders``: a signal resampled to the mesh phase, the order amplitudes of windows of whole mesh
periods, the Campbell diagram. numpy only: imports nothing else of the package, so the
real-time core (``realtime``) and the work on recordings (``offline``) stand on it side by side.
"""
