"""Importers: other stacks' ONNX policies into g1stack's contract, once, checked.

``import_policy`` reads a foreign ONNX file, infers what its metadata states (``sources``: one module per stack),
merges the user's declared contract (``g1stack.contract.declared_contract``) over it, refuses any key neither
provides or where the two disagree, and writes a new ONNX: the graph unchanged, the PolicySpec embedded, the source
file's name and sha256 in ``extra.imported_from``. Deploy and eval then cannot tell it from a g1stack export.
"""
