"""Decode video frames and audio from one file (PyAV), every frame with its presentation time.

Times are seconds on the file's own clock, measured from the container's start time, so a video
frame at ``t`` and the audio sample at ``t`` were presented together. Variable frame rate needs
no special case: each frame carries its own timestamp and nothing downstream assumes a fixed step.

References
----------
PyAV documentation, https://pyav.basswood-io.com/ (containers, streams, ``frame.time``).
"""

from __future__ import annotations

import warnings
from collections.abc import Iterator
from dataclasses import dataclass
from fractions import Fraction
from pathlib import Path

import numpy as np

from ..atomic import atomic_path
from ..audio.io import load_audio, resample, validate_audio
from ..errors import AudioInputError, TruncatedInputWarning, VideoInputError
from ..inputs import input_file


@dataclass(frozen=True)
class VideoInfo:
    """What a video file holds.

    Attributes
    ----------
    path : Path
    width, height : int
        Frame size (px).
    fps : float
        Average frame rate (frames/s) as the container states it; use the frame timestamps, not
        this, to place frames in time (variable-frame-rate files exist).
    duration : float
        Video stream duration (s), from the container metadata (approximate).
    n_frames : int
        Frame count from the metadata, 0 when the container does not say.
    has_audio : bool
    audio_sr : int or None
        Audio sample rate (Hz) of the first audio stream.
    audio_channels : int or None
    """

    path: Path
    width: int
    height: int
    fps: float
    duration: float
    n_frames: int
    has_audio: bool
    audio_sr: int | None
    audio_channels: int | None


def _open(path):
    import av  # lazy: 0.05 s to import, needed only to open a video (world imports this module)

    path = input_file(path, what="video file", expected="a video file, e.g. .mp4/.mpg", error=VideoInputError)
    try:
        return av.open(str(path))
    except Exception as exc:  # av.error.InvalidDataError and friends
        raise VideoInputError(
            f"cannot open {path} as a video: {exc} (expected a readable video file, e.g. .mp4/.mpg)"
        ) from exc


def _origin(container) -> float:
    """The container's start time (s); every timestamp we hand out is relative to it."""
    st = container.start_time
    return float(st) / 1e6 if st is not None else 0.0


def _container_duration(c, stream) -> float | None:
    """Duration (s) the header gives for ``stream`` (else the container's), or None."""
    if stream.duration is not None and stream.time_base is not None:
        return float(stream.duration * stream.time_base)
    return c.duration / 1e6 if c.duration is not None else None


def _check_decoded(path, what: str, decoded_s: float, header_s: float | None) -> None:
    """Warn (:class:`TruncatedInputWarning`) when less decoded than the header promises: an mp4
    cut short with its index in front decodes its first half without an error."""
    if header_s is None or not header_s > 0:
        return
    if decoded_s < header_s - max(0.5, 0.05 * header_s):
        warnings.warn(TruncatedInputWarning(
            f"{Path(path).name}: only {decoded_s:.2f} s of its {header_s:.2f} s of {what} decoded "
            "(the file is truncated or damaged); using the part that decoded"), stacklevel=3)


def probe(path) -> VideoInfo:
    """Read a video's metadata without decoding it.

    Raises
    ------
    VideoInputError
        The file does not exist, cannot be opened, or has no video stream.
    """
    c = _open(path)
    try:
        if not c.streams.video:
            raise VideoInputError(f"{path} has no video stream")
        vs = c.streams.video[0]
        cc = vs.codec_context
        rate = vs.average_rate or vs.guessed_rate or vs.base_rate
        fps = float(rate) if rate else 0.0
        if vs.duration is not None and vs.time_base is not None:
            duration = float(vs.duration * vs.time_base)
        elif c.duration is not None:
            duration = c.duration / 1e6
        else:
            duration = 0.0
        audio = c.streams.audio[0] if c.streams.audio else None
        return VideoInfo(
            path=Path(path),
            width=int(cc.width),
            height=int(cc.height),
            fps=fps,
            duration=duration,
            n_frames=int(vs.frames or 0),
            has_audio=audio is not None,
            audio_sr=int(audio.codec_context.sample_rate) if audio is not None else None,
            audio_channels=int(audio.codec_context.channels) if audio is not None else None,
        )
    finally:
        c.close()


def iter_frames(path) -> Iterator[tuple[float, np.ndarray]]:
    """Decode the first video stream frame by frame.

    Yields
    ------
    t : float
        Presentation time (s) from the container start.
    rgb : ndarray, shape (height, width, 3), uint8
        C-contiguous RGB image (what dlib and OpenCV expect; never a flipped view).

    Raises
    ------
    VideoInputError
        Unreadable file, no video stream, no decodable frame, or a decoding error mid-stream.
    """
    c = _open(path)
    try:
        if not c.streams.video:
            raise VideoInputError(f"{path} has no video stream")
        vs = c.streams.video[0]
        vs.thread_type = "AUTO"
        origin = _origin(c)
        n = 0
        last_t = -np.inf
        try:
            for frame in c.decode(vs):
                t = frame.time
                if t is None:  # no pts: fall back to the nominal rate
                    rate = float(vs.average_rate or 25)
                    t = origin + n / rate
                t = float(t) - origin
                if t <= last_t:  # B-frame reorder glitches: keep times strictly increasing
                    t = last_t + 1e-6
                last_t = t
                rgb = np.ascontiguousarray(frame.to_ndarray(format="rgb24"))
                n += 1
                yield t, rgb
        except VideoInputError:
            raise
        except Exception as exc:
            raise VideoInputError(
                f"{path}: decoding failed after {n} frame(s): {exc} (the file may be truncated or corrupt)"
            ) from exc
        if n == 0:
            raise VideoInputError(f"{path}: no decodable video frame (truncated or corrupt file?)")
        rate = float(vs.average_rate or 0) or 25.0
        _check_decoded(path, "video", last_t + 1.0 / rate, _container_duration(c, vs))
    finally:
        c.close()


def read_frames(path) -> tuple[np.ndarray, np.ndarray]:
    """All frames in memory: ``times (n,)`` s and ``frames (n, H, W, 3)`` uint8 RGB."""
    ts, fs = [], []
    for t, f in iter_frames(path):
        ts.append(t)
        fs.append(f)
    return np.asarray(ts, dtype=np.float64), np.stack(fs)


def read_audio(path, *, sr: int | None = None) -> tuple[np.ndarray, int, float]:
    """Decode the first audio stream of a video (or audio) file.

    Parameters
    ----------
    path : str or Path
        A video with an audio track, or a WAV/FLAC file (read with soundfile, ``t0 = 0``).
    sr : int or None
        Resample to this rate (Hz); ``None`` keeps the file's rate.

    Returns
    -------
    audio : ndarray, shape (channels, samples), float64 in [-1, 1]
    sr : int
    t0 : float
        Time (s) of the first sample on the same clock as :func:`iter_frames`.

    Raises
    ------
    AudioInputError
        No audio track, or no decodable audio.
    VideoInputError
        The file cannot be opened at all.
    """

    path = Path(path)
    if path.suffix.lower() in {".wav", ".flac", ".ogg"}:
        y, file_sr = load_audio(path, sr=sr, channels=None)
        return y, file_sr, 0.0
    c = _open(path)
    try:
        if not c.streams.audio:
            raise AudioInputError(
                f"{path} has no audio track; pass a separate audio file (e.g. --audio speech.wav)"
            )
        st = c.streams.audio[0]
        file_sr = int(st.codec_context.sample_rate)
        origin = _origin(c)
        chunks = []
        t0 = None
        try:
            for frame in c.decode(st):
                a = frame.to_ndarray()
                if frame.format.is_planar:
                    a = a.reshape(len(frame.layout.channels), -1)
                else:  # packed: samples interleaved in one row
                    a = a.reshape(-1, len(frame.layout.channels)).T
                if np.issubdtype(a.dtype, np.integer):
                    a = a.astype(np.float64) / float(np.iinfo(a.dtype).max + 1)
                if t0 is None:
                    t0 = (float(frame.time) - origin) if frame.time is not None else 0.0
                chunks.append(a.astype(np.float64, copy=False))
        except Exception as exc:
            if not chunks:
                raise AudioInputError(f"{path}: audio track cannot be decoded: {exc}") from exc
            # a truncated file: keep what decoded, the caller's length checks will see it
        if not chunks:
            raise AudioInputError(f"{path}: the audio track holds no decodable sample")
        y = np.concatenate(chunks, axis=1)
        _check_decoded(path, "audio", y.shape[1] / file_sr, _container_duration(c, st))
    finally:
        c.close()
    y = np.clip(y, -1.0, 1.0)
    y = validate_audio(y, file_sr, channels=None, name=f"audio of {path.name}")
    if sr is not None and int(sr) != file_sr:
        y = resample(y, file_sr, int(sr))
        file_sr = int(sr)
    return y, file_sr, float(t0 or 0.0)


class VideoStream:
    """A video's :class:`VideoInfo` plus its frames, decoded lazily when iterated.

    Iterating yields ``(t, rgb)`` exactly like :func:`iter_frames`; it can be iterated again
    (each pass decodes the file from the start). Attribute access falls through to ``info``
    (``stream.width``, ``stream.fps``...).
    """

    def __init__(self, path):
        self.path = Path(path)
        self.info = probe(self.path)

    def __iter__(self) -> Iterator[tuple[float, np.ndarray]]:
        return iter_frames(self.path)

    def __getattr__(self, name):
        if name == "info":
            raise AttributeError(name)
        return getattr(self.info, name)

    def __repr__(self) -> str:
        i = self.info
        return f"VideoStream({self.path.name!r}, {i.width}x{i.height}, {i.fps:.2f} fps, {i.duration:.2f} s)"


def read_av(path, *, audio=None, sr: int | None = None):
    """Open a video and decode its audio (or a separate audio file).

    Parameters
    ----------
    path : str or Path
        The video.
    audio : str or Path, optional
        A separate audio file to use instead of the video's own track (``t0 = 0``).
    sr : int or None
        Resample the audio to this rate (Hz).

    Returns
    -------
    video : VideoStream
        ``video.info`` and ``for t, rgb in video`` (lazy decoding, RGB uint8, times in s).
    audio : ndarray, shape (channels, samples)
    sr : int
    audio_t0 : float
        Time (s) of the first audio sample on the video's clock.

    Raises
    ------
    VideoInputError, AudioInputError
    """
    video = VideoStream(path)
    y, file_sr, t0 = read_audio(audio if audio is not None else path, sr=sr)
    return video, y, file_sr, t0


def strip_audio(src, dst) -> Path:
    """Copy the video stream of ``src`` into ``dst`` without its audio (re-encoded, MPEG-4 Part 2).

    Useful to build a "video without audio" input. Written atomically (:mod:`speakerloc.atomic`).
    """

    dst = Path(dst)
    _, frames = read_frames(src)
    info = probe(src)
    with atomic_path(dst) as tmp:
        write_video(tmp, frames, fps=info.fps or 25.0, fmt=dst.suffix.lstrip(".") or "mp4")
    return dst


def write_video(
    path,
    frames,
    *,
    fps: float = 25.0,
    audio=None,
    sr: int | None = None,
    fmt: str = "mp4",
) -> Path:
    """Encode ``frames (n, H, W, 3)`` uint8 RGB (and optional mono/stereo ``audio``) into a file.

    MPEG-4 Part 2 video (``mpeg4``, no extra codec needed) and AAC audio. Not atomic by itself;
    callers that need it write through :func:`speakerloc.atomic.atomic_path`.
    """

    import av  # lazy: 0.05 s to import, needed only to open a video (world imports this module)

    frames = np.asarray(frames)
    if frames.ndim != 4 or frames.shape[-1] != 3 or frames.dtype != np.uint8:
        raise VideoInputError(f"frames must be (n, H, W, 3) uint8, got {frames.shape} {frames.dtype}")
    h, w = frames.shape[1:3]
    c = av.open(str(path), mode="w", format=fmt)
    try:
        rate = Fraction(fps).limit_denominator(1001)
        vs = c.add_stream("mpeg4", rate=rate)
        vs.width, vs.height = w - w % 2, h - h % 2
        vs.pix_fmt = "yuv420p"
        vs.bit_rate = 2_000_000
        ast = None
        if audio is not None:
            audio = np.atleast_2d(np.asarray(audio, dtype=np.float32))
            ast = c.add_stream("aac", rate=int(sr))
            ast.layout = "mono" if audio.shape[0] == 1 else "stereo"
        for f in frames:
            vf = av.VideoFrame.from_ndarray(np.ascontiguousarray(f[: vs.height, : vs.width]), format="rgb24")
            for pkt in vs.encode(vf):
                c.mux(pkt)
        for pkt in vs.encode():
            c.mux(pkt)
        if ast is not None:
            n_ch = audio.shape[0]
            step = 1024
            for i in range(0, audio.shape[1], step):
                block = np.ascontiguousarray(audio[:, i : i + step])
                af = av.AudioFrame.from_ndarray(block, format="fltp", layout="mono" if n_ch == 1 else "stereo")
                af.sample_rate = int(sr)
                af.pts = i
                for pkt in ast.encode(af):
                    c.mux(pkt)
            for pkt in ast.encode():
                c.mux(pkt)
    finally:
        c.close()
    return Path(path)
