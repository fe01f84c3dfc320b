# lfd-server with its embedded (redb) skill store on a PersistentVolumeClaim.
# One replica: the embedded store is a single file that one process owns. For more
# replicas use the PostgreSQL-backed fleet (fleet.yaml).
#
#   kubectl apply -f deploy/k8s/lfd-server.yaml
#   kubectl port-forward svc/lfd-server 50051:50051
#
# The image reference assumes the image was loaded into the cluster's nodes (kind load,
# minikube image load, k3s ctr import) or pushed to a registry: change `image:` to suit.
apiVersion: v1
kind: Service
metadata:
  name: lfd-server
  labels:
    app.kubernetes.io/name: lfd-server
spec:
  type: ClusterIP
  selector:
    app.kubernetes.io/name: lfd-server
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
# Governing (headless) service of the StatefulSet: stable DNS for the pod.
apiVersion: v1
kind: Service
metadata:
  name: lfd-server-headless
  labels:
    app.kubernetes.io/name: lfd-server
spec:
  clusterIP: None
  selector:
    app.kubernetes.io/name: lfd-server
  ports:
    - name: grpc
      port: 50051
      targetPort: grpc
      appProtocol: grpc
---
apiVersion: apps/v1
kind: StatefulSet
metadata:
  name: lfd-server
  labels:
    app.kubernetes.io/name: lfd-server
spec:
  serviceName: lfd-server-headless
  replicas: 1
  selector:
    matchLabels:
      app.kubernetes.io/name: lfd-server
  template:
    metadata:
      labels:
        app.kubernetes.io/name: lfd-server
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
        fsGroup: 10001
        fsGroupChangePolicy: OnRootMismatch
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
              value: /var/lib/lfd/skills.redb
            # the embedded store's page cache, bytes (64 MiB, the default);
            # memory levels off at about this plus ~50 Mi, within the request
            - name: LFD_STORE_CACHE_BYTES
              value: "67108864"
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
          # grpc.health.v1 served by lfd-server itself (empty service name = whole server)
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
              memory: 128Mi
            limits:
              cpu: "1"
              memory: 512Mi
          securityContext:
            allowPrivilegeEscalation: false
            readOnlyRootFilesystem: true
            privileged: false
            capabilities:
              drop: ["ALL"]
          volumeMounts:
            - name: data
              mountPath: /var/lib/lfd
  volumeClaimTemplates:
    - metadata:
        name: data
        labels:
          app.kubernetes.io/name: lfd-server
      spec:
        accessModes: ["ReadWriteOnce"]
        resources:
          requests:
            storage: 1Gi
