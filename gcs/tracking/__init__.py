"""The tracking layer between a plan and the vehicle's command, per vehicle in the fleet frame:
offset-free tracking by a disturbance observer whose estimate is taken off the command
(`disturbance`), and each vehicle's steady-state error at its goal (`settling`).

Self-contained (numpy only), so it runs wherever the setpoint streams run
(gcs.streaming: the streamer's process or the station's loop).
"""
