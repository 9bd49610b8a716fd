"""The controllers an engineer would pick instead, on the same plants and scenarios:
computed torque (:mod:`.computed_torque`, arm), Kanayama's law (:mod:`.kanayama`,
unicycle), their sampled controllers and scenarios, and on-line NMPC with CasADi
(:mod:`.nmpc`, the optional extra ``taylor-npc[peers]``).

Built on :mod:`taylor_npc.control` only. :mod:`taylor_npc.peers.nmpc` imports casadi
when it is imported; nothing imports it at module level, so the rest runs without casadi.
"""
