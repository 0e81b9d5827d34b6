"""The notice before a physics kernel's first compile: printed once, only when it will compile."""

from types import SimpleNamespace

from mvm_env import compile_notice


class Kernel:
    """A dispatcher's face as announce() reads it: its name, overloads and numba cache."""

    def __init__(self, index: dict, compiled: bool = False):
        self.__name__ = "rk4_fake"
        self.overloads = {"sig": 1} if compiled else {}
        self._cache = SimpleNamespace(_cache_path="/some/cache",
                                      _cache_file=SimpleNamespace(_load_index=lambda: index))


def test_a_kernel_without_a_cache_entry_is_announced_once(capsys):
    k = Kernel({})
    compile_notice.announce(k)
    compile_notice.announce(k)
    err = capsys.readouterr().err.splitlines()
    assert len(err) == 1
    assert "rk4_fake" in err[0] and compile_notice.COLD_COMPILE in err[0]
    assert "/some/cache" in err[0]


def test_a_cached_or_compiled_kernel_is_silent(capsys):
    compile_notice.announce(Kernel({("sig", "cpu"): "file.nbc"}))
    compile_notice.announce(Kernel({}, compiled=True))
    assert capsys.readouterr().err == ""


def test_the_env_s_kernel_is_silent_once_it_ran(capsys):
    import gymnasium as gym

    from mvm_env.physics import rk4_period

    env = gym.make("mvm_env/Sprint-v3")
    env.reset(seed=0)
    env.step(env.action_space.sample())
    capsys.readouterr()
    compile_notice._seen.discard(rk4_period)
    compile_notice.announce(rk4_period)
    assert capsys.readouterr().err == ""
