"""Peers that need the optional extra ``taylor-npc[peers]`` (CasADi).

:mod:`taylor_npc.peers.nmpc` imports casadi when it is imported; nothing else in the
package imports this subpackage at module level, so the core runs without casadi.
"""
