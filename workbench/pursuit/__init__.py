"""Pursuit with the Chaplygin fish (Free 2019, §4.2–4.3): range dynamics,
tactics, the capture guarantee Eq. 4.32 and closed-loop pursuit simulation."""
