# Secret blushd-tokens: the tokens file (ROLE TOKEN [NAME] a line; ROLE
# viewer, operator or admin), mounted read-only at /etc/blush/tokens/tokens.
# The values below are placeholders: replace them before applying, e.g.
#   kubectl create secret generic blushd-tokens --from-file=tokens=./tokens \
#     --dry-run=client -o yaml | kubectl apply -f -
# blushd reads the file at start and on SIGHUP.
apiVersion: v1
kind: Secret
metadata:
  name: blushd-tokens
  labels:
    app.kubernetes.io/name: blushd
    app.kubernetes.io/part-of: blush
type: Opaque
stringData:
  tokens: |
    # ROLE TOKEN NAME
    operator CHANGE-ME-operator-token stage-operator
    viewer CHANGE-ME-viewer-token stage-viewers
