"""The flight recorder's pure parts: the arm as a URDF tree (urdf.py), the MCAP channels and
their message encodings (channels.py), the rotating MCAP file writer (writer.py) and reading
recordings back (inspect.py). No threads of its own except the writer's; the service that feeds
it from the running console is services/recorder.py."""
