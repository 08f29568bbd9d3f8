"""The top floor: roles on cores (launcher), the recorder, and the ``lanebus`` command line."""
