# openapi-python-client configuration for a Python client of openapi/openapi.json:
#   openapi-python-client generate --path openapi/openapi.json --output-path <dir>/hilstab_client \
#     --meta none --config openapi/client-config.yaml --custom-template-path openapi/client-templates
# (tests/api/test_generated_client.py does this and uses the client against a live server).
# client-templates/model.py.jinja keeps a field named "D" from clashing with the generator's local `d`.
project_name_override: hilstab-client
package_name_override: hilstab_client
post_hooks: []
# the approval badge is SVG text: read it as text rather than leave the response out
content_type_overrides:
  image/svg+xml: text/plain
