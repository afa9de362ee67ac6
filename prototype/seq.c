void matvec(const double *a, const double *y, double *out, int rows, int n){
  for(int i=0;i<rows;i++){ double s=0.0; for(int j=0;j<n;j++) s+=a[i*n+j]*y[j]; out[i]=s; }
}
