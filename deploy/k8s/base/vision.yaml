# Vision replicas (stateless; the per-frame cache lives on the shared data root). The overlay picks the backend:
# the oracle simulator on CPU (sim) or SAM3/GroundingDINO on one GPU per pod (gpu). Startup allows 15 min for
# downloading and warming models; readiness is /readyz (models loaded).
apiVersion: apps/v1
kind: Deployment
metadata:
  name: vision
spec:
  replicas: 1
  selector:
    matchLabels:
      app.kubernetes.io/name: vision
  template:
    metadata:
      labels:
        app.kubernetes.io/name: vision
      annotations:
        prometheus.io/scrape: "true"
        prometheus.io/port: "8001"
        prometheus.io/path: /metrics
    spec:
      terminationGracePeriodSeconds: 30
      securityContext:
        runAsNonRoot: true
        runAsUser: 10001
        runAsGroup: 10001
        fsGroup: 10001
        fsGroupChangePolicy: OnRootMismatch
      containers:
        - name: vision
          image: tab/vision
          args: [tab-vision]
          envFrom:
            - configMapRef:
                name: tab-env
          env:
            - name: TAB_SERVICE_TOKEN_FILE
              value: /run/secrets/tab/service_token
          ports:
            - name: http
              containerPort: 8001
          securityContext:
            allowPrivilegeEscalation: false
            readOnlyRootFilesystem: true
            capabilities:
              drop: [ALL]
          volumeMounts:
            # The whole volume, never a subPath: only then does the kubelet update the files when the Secret
            # changes (the services re-read them: rotation without a restart).
            - name: secrets
              mountPath: /run/secrets/tab
              readOnly: true
            - name: data
              mountPath: /data
            - name: tmp
              mountPath: /tmp
            - name: models
              mountPath: /models
          resources:
            requests: {cpu: "1", memory: 4Gi}
            limits: {memory: 16Gi}
          startupProbe:
            httpGet: {path: /healthz, port: http}
            periodSeconds: 5
            failureThreshold: 180
          livenessProbe:
            httpGet: {path: /healthz, port: http}
            periodSeconds: 10
            timeoutSeconds: 3
            failureThreshold: 3
          readinessProbe:
            httpGet: {path: /readyz, port: http}
            periodSeconds: 5
            timeoutSeconds: 3
            failureThreshold: 2
      volumes:
        # Created by the operator (docs/security.md, "Kubernetes"); a pod does not start without it.
        - name: secrets
          secret:
            secretName: tab-secrets
            defaultMode: 288  # 0440: owner and the pod's fsGroup (10001) read, nobody writes
            items:
              - key: service_token
                path: service_token
        - name: data
          persistentVolumeClaim:
            claimName: tab-data
        - name: tmp
          emptyDir: {}
        - name: models
          persistentVolumeClaim:
            claimName: tab-models
---
apiVersion: v1
kind: Service
metadata:
  name: vision
spec:
  # Headless: DNS answers every ready pod, and the agent (TAB_AGENT_RESOLVE_REPLICAS) spreads calls over them.
  clusterIP: None
  selector:
    app.kubernetes.io/name: vision
  ports:
    - name: http
      port: 8001
      targetPort: http
