# A fleet of stateless lfd-server replicas sharing one PostgreSQL skill store.
# PostgreSQL itself is not deployed here (use your managed database or operator); its
# connection URL comes from the Secret below. Replace the placeholder before applying,
# or create the Secret yourself and drop it from this file:
#
#   kubectl create secret generic lfd-postgres \
#     --from-literal=url='postgres://lfd:PASSWORD@postgres.example:5432/lfd'
#   kubectl apply -f deploy/k8s/fleet.yaml
apiVersion: v1
kind: Secret
metadata:
  name: lfd-postgres
  labels:
    app.kubernetes.io/name: lfd-fleet
type: Opaque
stringData:
  url: postgres://lfd:change-me@postgres:5432/lfd
---
apiVersion: v1
kind: Service
metadata:
  name: lfd-fleet
  labels:
    app.kubernetes.io/name: lfd-fleet
spec:
  type: ClusterIP
  selector:
    app.kubernetes.io/name: lfd-fleet
  ports:
    - name: grpc
      port: 50051
      targetPort: grpc
      protocol: TCP
      appProtocol: grpc
    - name: metrics
      port: 9464
      targetPort: metrics
      protocol: TCP
      appProtocol: http
---
apiVersion: apps/v1
kind: Deployment
metadata:
  name: lfd-fleet
  labels:
    app.kubernetes.io/name: lfd-fleet
spec:
  replicas: 2
  selector:
    matchLabels:
      app.kubernetes.io/name: lfd-fleet
  strategy:
    type: RollingUpdate
    rollingUpdate:
      maxUnavailable: 0
      maxSurge: 1
  template:
    metadata:
      labels:
        app.kubernetes.io/name: lfd-fleet
      # for Prometheus' kubernetes_sd "scrape annotated pods" configuration
      annotations:
        prometheus.io/scrape: "true"
        prometheus.io/port: "9464"
        prometheus.io/path: /metrics
    spec:
      automountServiceAccountToken: false
      terminationGracePeriodSeconds: 15
      securityContext:
        runAsNonRoot: true
        runAsUser: 10001
        runAsGroup: 10001
        seccompProfile:
          type: RuntimeDefault
      containers:
        - name: lfd-server
          image: localhost/lfd-server:latest
          imagePullPolicy: IfNotPresent
          env:
            - name: LFD_LISTEN
              value: 0.0.0.0:50051
            - name: LFD_STORE
              valueFrom:
                secretKeyRef:
                  name: lfd-postgres
                  key: url
            - name: LFD_METRICS_LISTEN
              value: 0.0.0.0:9464
            # traces: set LFD_OTLP_ENDPOINT to a collector's OTLP/gRPC receiver
            # (e.g. http://otel-collector.observability:4317)
            - name: RUST_LOG
              value: info
          ports:
            - name: grpc
              containerPort: 50051
              protocol: TCP
            - name: metrics
              containerPort: 9464
              protocol: TCP
          # Kubernetes' grpc probes speak plaintext. With --tls-cert on, probe with
          # exec: ["/usr/local/bin/lfd-server", "health", "--addr", "127.0.0.1:50051",
          #        "--tls-ca", "/tls/ca.pem"]  (plus --tls-client-cert/--tls-client-key for mTLS)
          startupProbe:
            grpc:
              port: 50051
            periodSeconds: 1
            failureThreshold: 30
          readinessProbe:
            grpc:
              port: 50051
            periodSeconds: 5
            timeoutSeconds: 2
            failureThreshold: 2
          livenessProbe:
            grpc:
              port: 50051
            periodSeconds: 10
            timeoutSeconds: 3
            failureThreshold: 3
          resources:
            requests:
              cpu: 100m
              memory: 64Mi
            limits:
              cpu: "1"
              memory: 512Mi
          securityContext:
            allowPrivilegeEscalation: false
            readOnlyRootFilesystem: true
            privileged: false
            capabilities:
              drop: ["ALL"]
