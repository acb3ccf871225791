"""TD3 training (stable-baselines3) for the UAV trajectory: Algorithm 1 on the
paper variant, the generalising full variant, and the dynamic-network flight.
Needs the ``train`` extra."""

from .algorithm1 import Greedy, PaperTrainer, TrainingInterrupted, greedy_trajectory, make_td3
from .config import TD3Config
from .flight import Flight, fly_path

__all__ = [
    "Flight",
    "Greedy",
    "PaperTrainer",
    "TD3Config",
    "TrainingInterrupted",
    "fly_path",
    "greedy_trajectory",
    "make_td3",
]
