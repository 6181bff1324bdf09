"""speakerloc: a robot with two ears, a camera and a pan/tilt head learns to find who is talking.

Follows Gonzalez-Billandon, Grasse, Tata, Sciutti & Rea (2020), "Self-supervised reinforcement
learning for speaker localisation with the iCub humanoid robot". See ``DESIGN.md`` for the map.
"""

__version__ = "0.1.0"
