"""The task: safe YAML, the task-file schema, paths, and the problem built from them."""
