"""Motor-bus set-up tools (``g1stack hw find-port|scan|set-id|set-baud|calibrate``): one tool per module."""
