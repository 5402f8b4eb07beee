"""The studio (``mvrender studio``): a local page that plays a song live in WebGL with its audio and
edits its camera, lights and poses; ``server`` serves it, ``session`` holds one song's state."""
