"""The tracking layer between a plan and the vehicle's command, per vehicle in the fleet frame:
offset-free tracking by a disturbance observer whose estimate is taken off the command
(`disturbance`), the state predicted over the vehicle's response lag (`prediction`), both
replaying the commands sent (`commands`), each vehicle's margin widened from its measured
tracking (`margins`) and its steady-state error at its goal (`settling`).

Self-contained (numpy only), so it runs wherever the setpoint streams run
(gcs.streaming: the streamer's process or the station's loop).
"""
