"""quadloop's frame contract and run protocol for processes written in Python.

`quadloop.frames` needs only the standard library; `quadloop.bus` needs the `iceoryx2`
package (PyPI, 0.10.0). docs/bridge.md, "Python", says how to use them.
"""
