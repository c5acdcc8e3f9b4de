"""Layer 3a, tasks: the controller, the navigation tasks and the closed-loop episode."""

from lmsel.tasks.episode import EpisodeResult, Trace, episode_function, run_episode
from lmsel.tasks.selection import DecisionContext, EpisodeInfo, Selector
from lmsel.tasks.tasks import Task, make_task

__all__ = [
    "DecisionContext",
    "EpisodeInfo",
    "EpisodeResult",
    "Selector",
    "Task",
    "Trace",
    "episode_function",
    "make_task",
    "run_episode",
]
