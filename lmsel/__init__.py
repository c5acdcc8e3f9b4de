"""lmsel: learned landmark selection for fixed-capacity UKF-SLAM on small robots.

Layers, lowest first (imports only point down):
    config, errors, angles, seeding   shared foundations
    lmsel.world                       the simulated world: landmarks, true motion, sensor
    lmsel.slam                        estimation: fixed-capacity UKF-SLAM
    lmsel.tasks                       controller, navigation tasks, the episode loop
    lmsel.selectors                   decisions: which landmarks to keep
    lmsel.evaluation                  experiments: many episodes, statistics, figures
    lmsel.cli                         the command line
"""

__version__ = "0.1.0"
