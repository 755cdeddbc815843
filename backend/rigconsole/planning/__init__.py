"""Autonomous collision-free motion: goals, RRT-Connect with whole-edge checks, shortcutting,
time parameterization (ruckig), and the plan service that stores, previews and executes plans.

Modules: checker.py (state and edge validity, the edge resolution argument), rrt.py (the
planner and shortcutting), timing.py (ruckig), planner.py (one query end to end), goals.py
(named poses, joint goals, TCP goals through every IK branch), service.py (worker thread,
storage, execution through the servo loop).
"""
