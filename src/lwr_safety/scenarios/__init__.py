"""The named scenarios shipped with the package, as YAML files."""
