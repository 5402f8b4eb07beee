"""Drum transcription: audio → a General MIDI drum part with its tempo map (the paper's percussion
recogniser, figure 1's front end). numpy and scipy only: a small onset network whose weights
(network.npz) `make setup` trains into the package folder and a wheel carries; nothing downloaded.

    from mvrender.transcribe import transcribe_file
    part = transcribe_file(Path("song.wav"), Path("drums.mid"))

Sits beside video/: it takes the audio decoding (video.ffmpeg) and the onset detector (video.onsets) from
there, and nothing from animation/ or scene/.
"""

from mvrender.transcribe.drums import METHOD, DrumPart, source_text, transcribe, transcribe_file

__all__ = ["METHOD", "DrumPart", "source_text", "transcribe", "transcribe_file"]
