"""The paper's layer imports and runs with every package above numpy/scipy unavailable."""

import subprocess
import sys
import textwrap

BLOCKED = ("fmpy", "pythonfmu", "yaml", "mcap", "matplotlib", "dask", "distributed",
           "jsonschema", "orjson", "casadi")


def test_control_and_peers_run_without_upper_packages():
    code = textwrap.dedent(
        f"""
        import sys
        BLOCKED = {BLOCKED!r}
        class Block:
            def find_spec(self, name, path=None, target=None):
                if name.split('.')[0] in BLOCKED:
                    raise ImportError('blocked: ' + name)
        sys.meta_path.insert(0, Block())
        import importlib, pkgutil
        import taylor_npc.control, taylor_npc.peers
        names = []
        for pkg in (taylor_npc.control, taylor_npc.peers):
            for info in pkgutil.iter_modules(pkg.__path__, pkg.__name__ + '.'):
                if info.name != 'taylor_npc.peers.nmpc':  # needs casadi, the [peers] extra
                    importlib.import_module(info.name)
                    names.append(info.name)
        from taylor_npc import presets, simulate
        r = simulate(presets.get('arm-nominal-tight').with_(t_final=0.05))
        assert r.error is None and r['q'].shape == (51, 2)
        loaded = sorted(k for k in sys.modules if k.split('.')[0] in BLOCKED)
        above = sorted(k for k in sys.modules if k.startswith('taylor_npc.')
                       and k.split('.')[1] not in ('control', 'peers'))
        assert not loaded and not above, (loaded, above)
        print(len(names))
        """
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    assert int(out.stdout.strip()) >= 20  # 16 control modules and 4 peers modules
