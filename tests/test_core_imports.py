"""The core imports and runs with fmpy and pythonfmu unavailable."""

import subprocess
import sys
import textwrap


def test_core_runs_without_fmi_packages():
    code = textwrap.dedent(
        """
        import sys
        class Block:
            def find_spec(self, name, path=None, target=None):
                if name.split('.')[0] in ('fmpy', 'pythonfmu'):
                    raise ImportError('blocked: ' + name)
        sys.meta_path.insert(0, Block())
        import importlib, pkgutil, taylor_npc
        core = ['gains', 'arm_model', 'unicycle_model', 'law_general', 'law_arm', 'law_unicycle',
                'observer', 'references', 'controllers', 'plant', 'integrators', 'scenarios',
                'simulate', 'presets', 'errors', 'limits']
        for m in core:
            importlib.import_module('taylor_npc.' + m)
        from taylor_npc import presets, simulate
        r = simulate(presets.get('arm-nominal-tight').with_(t_final=0.05))
        assert r.error is None and r['q'].shape == (51, 2)
        assert not any(k.split('.')[0] in ('fmpy', 'pythonfmu') for k in sys.modules)
        print('ok')
        """
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "ok"
