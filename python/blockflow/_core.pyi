# The native module that the blockflow package wraps (python/src/module.cpp). Use the package's
# functions (blockflow.run, ...): they check every argument and hand it over in the form below
# (paths as os.fsencode's bytes, plugin folders as a list, documents and values as plain JSON).
from typing import Any, Optional, Union

__version__: str
plugin_abi: int

_Path = Union[bytes, str]
_PluginPath = Optional[list[_Path]]

def run(graph: Union[_Path, dict], set: Optional[dict] = ..., out: Optional[_Path] = ...,
        plugin_path: _PluginPath = ..., solver: Optional[str] = ...) -> dict[str, Any]: ...
def validate(graph: Union[_Path, dict], set: Optional[dict] = ..., plugin_path: _PluginPath = ...,
             solver: Optional[str] = ...) -> dict[str, Any]: ...
def dot(graph: Union[_Path, dict], set: Optional[dict] = ..., plugin_path: _PluginPath = ...) -> str: ...
def blocks(plugin_path: _PluginPath = ...) -> list[dict[str, Any]]: ...
def failed_plugins(plugin_path: _PluginPath = ...) -> dict[str, str]: ...
def study(study: Union[_Path, dict], jobs: Optional[int] = ..., out: _Path = ...,
          resume: bool = ..., plugin_path: _PluginPath = ...) -> dict[str, Any]: ...
